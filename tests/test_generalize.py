"""Is the accuracy real? Splits, baselines and fresh flights on the smoke profile."""

import json

import numpy as np
import pandas as pd
import pytest

from aerofdc.artifacts import Artifacts
from aerofdc.config import compose, validate
from aerofdc.data.faults import N_CLASSES
from aerofdc.data.folds import generalization_splits
from aerofdc.errors import InputError
from aerofdc.nets.baselines import ShallowSdiCnn, row_features
from aerofdc.nets.kinds import Vgg16
from aerofdc.nets.model import build_vgg16_fdc
from aerofdc.nets.modelfile import ModelMeta, save_model_file


def test_shallow_cnn_takes_the_raw_sdi_with_2x2_valid_convolutions():
    import torch

    net = ShallowSdiCnn()
    assert net(torch.zeros(3, 1, 15, 31)).shape == (3, 10)
    assert all(
        m.kernel_size == (2, 2) and m.padding == (0, 0)
        for m in net
        if isinstance(m, torch.nn.Conv2d)
    )


def test_row_features_see_a_drift_and_extra_noise():
    rng = np.random.default_rng(0)
    sdi = rng.random((2, 15, 31)).astype(np.float32)
    sdi[1, 2] = np.linspace(0, 1, 31)  # a ramp: smooth, so its mean |first difference| is small
    feats = row_features(sdi)
    assert feats.shape == (2, 15 * 7)
    rough = feats[:, 2 * 15 + 2]  # mean |first difference| block, row 2
    assert rough[1] < rough[0] / 5


def test_leave_one_aircraft_out_never_tests_on_a_training_aircraft():
    meta = pd.DataFrame(
        {
            "aircraft": ["A"] * 6 + ["B"] * 6 + ["C"] * 6,
            "flight": ["A1"] * 6 + ["B1"] * 6 + ["C1"] * 6,
            "segment": [0, 0, 1, 1, 2, 2] * 3,
        }
    )
    folds = pd.DataFrame(
        {"splitter": "random", "fold": 0, "window": np.arange(18), "role": ["train"] * 18}
    )
    table, splits = generalization_splits(folds, meta, 0.3, 0)
    assert [s.test_aircraft for s in splits] == ["all", "all", "A", "B", "C"]
    loao = table[table.splitter == "loao"]
    for k, aircraft in enumerate(["A", "B", "C"]):
        part = loao[loao.fold == k].set_index("window").role
        test_aircraft = set(meta.aircraft[part[part == "test"].index])
        assert test_aircraft == {aircraft}
        assert aircraft not in set(meta.aircraft[part[part != "test"].index])
        assert (part == "val").any() and (part == "train").any()


@pytest.fixture(scope="module")
def generalized(dvc_repo):
    """The smoke pipeline after generalize (dvc_repo ran every stage)."""
    return dvc_repo


def test_generalization_report_has_every_split_model_and_the_detector(generalized):
    reports = generalized / "reports"
    rows = pd.read_csv(reports / "generalization.csv")
    assert set(rows.split) == {"random", "grouped", "leave-one-aircraft-out"}
    assert set(rows.model) == {"vgg16", "shallow_cnn", "boosting"}
    assert set(rows[rows.split == "leave-one-aircraft-out"].test_aircraft) == {"B1", "B2", "D", "Y"}
    assert (rows.test_windows > 0).all()
    fresh = pd.read_csv(reports / "generalization_fresh.csv")
    assert (
        set(fresh.model) == {"vgg16", "shallow_cnn", "boosting"} and (fresh.test_windows > 0).all()
    )
    detector = pd.read_csv(reports / "generalization_detector.csv")
    assert set(detector.flight) == {"B1_cruise", "B1_free", "B2_lto", "D_cruise", "Y_lto"}
    assert (detector.faults > 0).all() and (detector.windows_per_s > 0).all()
    unseen = detector[detector.model.str.startswith("vgg16 trained without")]
    assert all(
        unseen.model == "vgg16 trained without " + unseen.aircraft
    )  # only aircraft it never saw
    assert set(unseen.aircraft) == {"B1", "B2", "D", "Y"} and "f1 beta drift" in detector
    text = (reports / "generalization.md").read_text()
    assert (
        "leave-one-aircraft-out" in text
        and "Fresh flights" in text
        and "flight-log detector" in text
    )
    metrics = json.loads((reports / "generalization_metrics.json").read_text())
    assert "grouped/boosting" in metrics and "detection_rate" in metrics["detector"]
    for (split, model), part in rows.groupby(["split", "model"]):  # the table's, to its 4 digits
        assert metrics[f"{split}/{model}"]["accuracy"] == pytest.approx(
            part.accuracy.mean(), abs=1e-4
        ), (split, model)
    clean = pd.read_csv(reports / "generalization_clean.csv")  # every flight again, no fault
    assert set(clean.flight) == set(detector.flight) and (clean.hours > 0).all()
    assert list(clean.columns[:5]) == [
        "flight",
        "aircraft",
        "hours",
        "false_alarms",
        "false_alarms_per_hour",
    ]
    assert np.allclose(
        clean.false_alarms_per_hour, clean.false_alarms / clean.hours, rtol=1e-3, atol=1e-3
    )
    assert "fault-free flights" in text and metrics["fault_free"]["hours"] == pytest.approx(
        clean.hours.sum(), rel=1e-3
    )


def test_an_unseen_aircraft_gets_its_decision_rule_three_ways(generalized):
    reports = generalized / "reports"
    steps = pd.read_csv(reports / "generalization_unseen.csv")
    detector = pd.read_csv(reports / "generalization_detector.csv")
    metrics = json.loads((reports / "generalization_metrics.json").read_text())
    assert set(steps.aircraft) == {"B1", "B2", "D", "Y"}
    for aircraft, part in steps.groupby("aircraft"):
        assert list(part.step) == ["plain answers", "rule from its validation", "calibrated"]
        plain = part.iloc[0]
        assert (plain.k, plain.n, plain.threshold) == (1, 1, 0)
        # the plain answers are the detector table's rows of the same net on the same flights
        same = detector[detector.model == f"vgg16 trained without {aircraft}"]
        assert (plain.windows, plain.faults) == (same.windows.sum(), same.faults.sum())
        assert plain.detected == same.detected.sum()
        # calibrated on fault-free flight of the aircraft, its false alarms counted on the rest
        assert (part.calibrated_on_hours > 0).all() and (part.fault_free_hours > 0).all()
        assert np.allclose(
            part.false_alarms_per_hour, part.false_alarms / part.fault_free_hours, rtol=1e-2
        )  # the hours are written to 4 digits
    calibrated = steps[steps.step == "calibrated"]
    assert metrics["unseen/calibrated"]["detection_rate"] == pytest.approx(
        calibrated.detected.sum() / calibrated.faults.sum(), abs=1e-4
    )
    assert (
        "never saw: the decision rule chosen three ways"
        in (reports / "generalization.md").read_text()
    )


def test_the_random_row_refuses_a_fold0_net_trained_on_other_folds(smoke_run, tmp_path):
    cfg = validate(
        compose(
            "smoke", [f"paths.data={smoke_run / 'data'}", f"paths.models={tmp_path / 'models'}"]
        )
    )
    path = Artifacts.of(cfg).finetuned("all_tile", 0) / "model.pt"
    path.parent.mkdir(parents=True)
    save_model_file(
        path,
        build_vgg16_fdc(N_CLASSES, cfg.model.width, cfg.model.arch),
        ModelMeta("all_tile", 32, 0.5, 0.25, splitter="grouped"),
    )
    vgg16 = Vgg16(cfg, smoke_run / "data" / "folds" / "folds.parquet", "all_tile")
    with pytest.raises(InputError, match=r"model\.pt: trained on 'grouped' folds"):
        vgg16.fit("random", 0)

"""`make fidelity`: a trial and a full re-training per criterion x ratio, scored on validation
data, their rank correlation per criterion, and a rerun under another trial recipe that re-trains
only the trials."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from test_learning import synthetic_store

from aerofdc.artifacts import Artifacts
from aerofdc.config import compose, validate
from aerofdc.io import write_text
from aerofdc.nets.model import vgg16_fdc_of
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.report.fidelity import summary
from aerofdc.studies import fidelity


def test_bad_ratios_are_refused_in_one_line(capsys):
    assert fidelity.main(["--ratios", "0.5", "1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fidelity: error: --ratios:") and "\n" not in err


def test_a_missing_params_file_is_named(tmp_path, capsys):
    assert fidelity.main(["--params", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: no such params file" in capsys.readouterr().err


def test_rho_is_the_spearman_correlation_of_trial_and_full_scores_per_criterion():
    full = [0.9, 0.8, 0.7, 0.6]
    points = pd.DataFrame(
        {
            "criterion": ["alike"] * 4 + ["reversed"] * 4 + ["one_swap"] * 4,
            "trial_val_acc": [0.5, 0.4, 0.3, 0.2] + [0.2, 0.3, 0.4, 0.5] + [0.4, 0.5, 0.3, 0.2],
            "full_val_acc": full * 3,
            "trial_seconds": 1.0,
            "full_seconds": 10.0,
        }
    )
    rho = summary(points, "a recipe").set_index("criterion").spearman_rho
    assert rho.to_dict() == pytest.approx({"alike": 1.0, "reversed": -1.0, "one_swap": 0.8})


def test_rho_per_criterion_and_a_new_trial_recipe_reruns_the_trials_only(tmp_path):
    # the synthetic task of tests/test_learning.py and an untrained parent: the study's
    # bookkeeping, not what the nets learn (that is `make fidelity` on the cpu profile)
    synthetic_store(tmp_path / "data")
    art = Artifacts(tmp_path / "data", tmp_path / "models", tmp_path / "reports")

    def config(trial_epochs: int):
        return validate(
            compose(
                "smoke",
                [
                    f"paths.data={art.data}",
                    f"paths.models={art.models}",
                    f"paths.reports={art.reports}",
                    f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
                    "prune.criteria=[l1,random]",
                    "prune.epochs=2",
                    f"tune.epochs={trial_epochs}",
                    "tune.prefix=false",  # a short trial of its own
                    "tune.train_fraction=0.5",  # else a 2-epoch trial is the full re-training
                    "runtime.threads=1",
                ],
            )
        )

    cfg = config(1)
    torch.manual_seed(0)
    m = cfg.model
    meta = ModelMeta("all_tile", 32, m.mean, m.std, arch=m.arch, width=m.width, fold=0)
    save_model_file(art.fold_file("all_tile", 0, "model"), vgg16_fdc_of(m), meta)
    write_text(art.augment_pick, json.dumps({"method": "all_tile"}))
    rows = tmp_path / "rows"
    torch.set_num_threads(1)

    rho = fidelity.run(cfg, [0.5, 0.9], rows)
    assert list(rho.criterion) == ["l1", "random"] and set(rho.ratios) == {2}
    points = pd.read_csv(art.report("fidelity", "points"))
    assert np.allclose(rho.spearman_rho, summary(points, "").spearman_rho, equal_nan=True)
    assert len(points) == 4 and points.trial_val_acc.between(0, 1).all()
    for _, part in points.groupby("criterion"):  # a higher ratio keeps fewer parameters
        assert part.sort_values("ratio").parameters.is_monotonic_decreasing
    assert art.report("fidelity", "figure").stat().st_size > 10_000
    assert len(list(rows.glob("*.json"))) == 8

    again = fidelity.run(config(2), [0.5, 0.9], rows)
    assert len(list(rows.glob("*.json"))) == 12  # four new trials, no full re-training
    recipe = "2 epochs on 0.5 of the training windows"
    assert set(again.trial_recipe) == {recipe}
    assert list(pd.read_csv(art.report("fidelity", "table")).trial_recipe.unique()) == [recipe]


def test_the_full_re_training_ranks_from_the_first_epoch_whose_ranking_then_holds():
    from aerofdc.report.fidelity import early_ranking

    # three ratios: epoch 1 ranks them backwards, epoch 2 right, epoch 3 swaps two, 4 right
    curves = [[0.1, 0.6, 0.7, 0.9], [0.2, 0.5, 0.8, 0.8], [0.3, 0.4, 0.5, 0.7]]
    assert early_ranking(curves) == (4.0, 1.0)  # epoch 2 ranks right, but 3 does not
    curves[1][2] = 0.6
    assert early_ranking(curves) == (2.0, 1.0)
    assert all(np.isnan(early_ranking([])))


def test_early_stopping_ends_a_curve_once_it_has_not_risen_for_the_patience():
    from aerofdc.report.fidelity import early_stopping, patience_table

    rising, plateau = [0.1, 0.2, 0.3, 0.4, 0.5], [0.5, 0.6, 0.6, 0.55, 0.7]
    assert early_stopping([rising], 1) == (0, 0, 0.0)
    # patience 2: the plateau ends after epoch 4 (two epochs below 0.6), losing 0.7 - 0.55
    stopped, saved, lost = early_stopping([rising, plateau], 2)
    assert (stopped, saved) == (1, 1) and lost == pytest.approx(0.15)
    assert early_stopping([plateau], 3) == (0, 0, 0.0)
    table = patience_table({"a": [rising], "b": [plateau]})
    assert list(table.patience) == [1, 2, 3, 4, 5] and set(table.retrainings) == {2}
    assert list(table.stopped_early) == [1, 1, 0, 0, 0]

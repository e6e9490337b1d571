"""Evaluation: Table 5's arithmetic, scores, and the evaluate stage on the smoke profile."""

import contextlib
import json
import os
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch

from aerofdc.nets.evaluate import scores
from aerofdc.nets.table5 import best_net, table5
from aerofdc.report.pruning import table5_markdown


def rows(criterion, before_acc, after_acc, pruned="budget"):
    net = criterion if pruned == "budget" else f"{criterion}_{pruned}"
    common = {"criterion": criterion, "pruned": pruned, "size_mib": 0, "size_mb": 0}
    out = []
    for fold in (0, 1):
        out.append(
            {
                **common,
                "fold": fold,
                "stage": "before",
                "net": "unpruned",
                "parameters": 1000,
                "size_mib": 4.0,
                "size_mb": 4.2,
                "latency_ms": 10.0,
                "accuracy": before_acc[fold],
            }
        )
        out.append(
            {
                **common,
                "fold": fold,
                "stage": "after",
                "net": net,
                "parameters": 10,
                "size_mib": 0.05,
                "size_mb": 0.052,
                "latency_ms": 2.5,
                "accuracy": after_acc[fold],
            }
        )
    return out


@contextlib.contextmanager
def mlflow_store(uri: str):
    """Tracking and registry at `uri` for the block; set_tracking_uri exports
    MLFLOW_TRACKING_URI, so the environment is put back as it was."""
    saved = dict(os.environ)
    try:
        mlflow.set_tracking_uri(uri)
        mlflow.set_registry_uri(uri)
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def test_table5_gives_relative_changes_and_accuracy_in_points():
    t = table5(pd.DataFrame(rows("taylor", [0.90, 0.80], [0.92, 0.84])))
    by = t.set_index("quantity")
    assert by.loc["parameters", "change"] == pytest.approx(-0.99)
    assert by.loc["latency_ms", "change"] == pytest.approx(-0.75)
    assert by.loc["accuracy_pct", "before"] == pytest.approx(85) and by.loc[
        "accuracy_pct", "after"
    ] == pytest.approx(88)
    assert by.loc["accuracy_pct", "change"] == pytest.approx(3.0)  # points, as the paper's 1.53%
    text = table5_markdown(t, "header")
    assert "## taylor: budget net" in text and "+3.00 points" in text and "-99.00 %" in text


def test_table5_has_a_block_per_pruned_net_of_a_criterion():
    both = pd.DataFrame(
        rows("l1", [0.90, 0.80], [0.80, 0.70]) + rows("l1", [0.90, 0.80], [0.84, 0.80], "near")
    )
    t = table5(both)
    change = t[t.quantity == "accuracy_pct"].set_index("net").change
    assert change.to_dict() == pytest.approx({"l1": -10.0, "l1_near": -3.0})
    text = table5_markdown(t, "header")
    assert text.index("## l1: budget net") < text.index("## l1: near net")


def test_scores_per_class_and_confusion():
    labels = np.array([0, 0, 1, 1, 2, 9])
    predicted = np.array([0, 1, 1, 1, 2, 0])
    s = scores(labels, predicted)
    assert s["accuracy"] == pytest.approx(4 / 6)
    assert (
        s["confusion"].shape == (10, 10) and s["confusion"].sum() == 6 and s["confusion"][9, 0] == 1
    )
    assert s["per_class"].set_index("class").loc[1, "precision"] == pytest.approx(2 / 3)


def test_macro_f1_is_the_mean_over_present_classes_as_in_training():
    from torchmetrics.classification import MulticlassF1Score

    labels = np.array([0, 0, 1, 1, 2, 9, 4])
    predicted = np.array([0, 1, 1, 1, 2, 0, 5])  # 3, 6, 7 and 8 absent from both; 9 never predicted
    f1 = scores(labels, predicted)["macro_f1"]
    assert f1 == pytest.approx(np.mean([0.5, 0.8, 1.0, 0.0, 0.0, 0.0]))  # classes 0, 1, 2, 4, 5, 9
    training = MulticlassF1Score(10, average="macro")(
        torch.from_numpy(predicted), torch.from_numpy(labels)
    )
    assert f1 == pytest.approx(float(training))


def pruned_rows(
    nets: dict[str, list[tuple[float, float, float]]], pruned="budget", parameters=None
) -> pd.DataFrame:
    """pruning_folds.csv rows as evaluate writes them: per criterion, one (val_acc, test
    accuracy, latency_ms) per fold, each beside its unpruned parent's row."""
    rows = []
    for criterion, folds in nets.items():
        for fold, (val_acc, accuracy, latency) in enumerate(folds):
            size = (parameters or {}).get(criterion, 10)
            common = {"criterion": criterion, "pruned": pruned, "fold": fold, "parameters": size}
            rows.append({**common, "stage": "before", "accuracy": 0.99, "latency_ms": 1.0})
            rows.append(
                {
                    **common,
                    "stage": "after",
                    "val_acc": val_acc,
                    "accuracy": accuracy,
                    "latency_ms": latency,
                }
            )
    return pd.DataFrame(rows)


def test_evaluate_picks_by_mean_validation_accuracy_never_test_accuracy():
    nets = {
        "random": [(0.60, 0.95, 1.0), (0.62, 0.95, 1.0)],  # the best test accuracy, the fastest
        "l1": [(0.80, 0.70, 3.0), (0.70, 0.70, 3.0)],  # mean val 0.75: the pick
        "l2": [(0.90, 0.70, 2.0), (0.50, 0.70, 2.0)],  # the best fold 0, mean val 0.70
    }
    assert best_net(pruned_rows(nets), "near") == ("l1", "budget")  # no near net: budget's


def test_evaluate_breaks_a_validation_tie_by_mean_latency():
    nets = {
        "l1": [(0.75, 0.9, 2.0), (0.75, 0.9, 4.0)],  # mean latency 3.0
        "taylor": [(0.75, 0.8, 1.0), (0.75, 0.8, 4.0)],  # the same val, mean latency 2.5
        "l2": [(0.75, 0.9, 9.0), (0.75, 0.9, 9.0)],
    }
    assert best_net(pruned_rows(nets), "budget") == ("taylor", "budget")
    reordered = {k: nets[k] for k in ("l2", "l1")}
    assert best_net(pruned_rows(reordered), "budget") == ("l1", "budget")  # whatever the order


def test_of_the_near_nets_the_smallest_is_registered_then_the_more_accurate():
    budget = pruned_rows({"l1": [(0.95, 0.9, 1.0)], "l2": [(0.60, 0.9, 1.0)]})
    sizes = {"random": 500, "l1": 300, "taylor": 300}
    near = pruned_rows(
        {c: [(acc, 0.5, 1.0)] for c, acc in (("random", 0.99), ("l1", 0.90), ("taylor", 0.91))},
        "near",
        sizes,
    )
    both = pd.concat([budget, near])
    assert best_net(both, "near") == ("taylor", "near")
    assert best_net(both, "budget") == ("l1", "budget")


def test_table5_has_a_block_per_criterion(evaluated):
    t = pd.read_csv(evaluated / "reports" / "pruning.csv")
    assert list(dict.fromkeys(t.criterion)) == ["random", "l1", "l2", "taylor"]
    assert set(t.quantity) == {"parameters", "size_mib", "size_mb", "latency_ms", "accuracy_pct"}
    params = t[t.quantity == "parameters"]
    # `evaluated` prunes half the channels: about a quarter of the parameters stay (measured 0.251)
    assert (params.after < params.before).all() and (params.change < -0.7).all()
    folds = pd.read_csv(evaluated / "reports" / "pruning_folds.csv")
    assert {"latency_ms", "latency_ms_64", "onnx_latency_ms", "macs", "bytes", "threads"} <= set(
        folds.columns
    )
    assert (
        folds[folds.stage == "after"].macs.to_numpy()
        < folds[folds.stage == "before"].macs.to_numpy()
    ).all()


def test_metrics_and_figures_are_written(evaluated):
    reports = evaluated / "reports"
    metrics = json.loads((reports / "metrics.json").read_text())
    assert metrics["best_criterion"] in ("random", "l1", "l2", "taylor") and "unpruned" in metrics
    for name in ("random", "l1", "l2", "taylor"):  # each pruned net in ONNX Runtime too
        assert metrics[name]["onnx_latency_ms"] > 0
    for name in ("unpruned", "random", "l1", "l2", "taylor"):
        assert (reports / "confusion" / f"{name}.png").stat().st_size > 10_000
    assert (reports / "feature_maps.png").stat().st_size > 10_000


def test_best_pruned_net_is_registered_and_predicts(evaluated):
    best = json.loads((evaluated / "reports" / "best_model.json").read_text())
    with mlflow_store(f"sqlite:///{evaluated / 'mlflow.db'}"):
        model = mlflow.pyfunc.load_model(best["uri"])
    sdi = np.load(evaluated / "data" / "sdi" / "sdi.npy")[:5]
    probabilities = np.asarray(model.predict(sdi))
    assert probabilities.shape == (5, 10) and np.allclose(probabilities.sum(1), 1, atol=1e-5)
    assert best["parent"].endswith("/model.pt") and best["pruned"].endswith(
        f"{best['criterion']}/fold0.pt"
    )


def test_registering_the_same_net_again_reuses_its_version(evaluated, tmp_path):
    from mlflow.tracking import MlflowClient

    from aerofdc.registry import register

    best = json.loads((evaluated / "reports" / "best_model.json").read_text())
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    with mlflow_store(uri):
        mlflow.set_experiment(
            "registry"
        )  # not the experiment an earlier test made active elsewhere
        versions = []
        for _ in range(2):  # evaluate rerun on the same net
            with mlflow.start_run():
                versions.append(register(Path(evaluated / best["pruned"]), "fdc", "best"))
        with mlflow.start_run():
            other = register(Path(evaluated / best["parent"]), "fdc", "best")
    client = MlflowClient(uri)
    assert versions == ["1", "1"] and other == "2"
    assert len(client.search_model_versions("name = 'fdc'")) == 2
    assert str(client.get_model_version_by_alias("fdc", "best").version) == "2"


def test_the_pareto_report_lists_each_criterions_front_by_size_and_draws_it(tmp_path):
    from aerofdc.report.figure import save_figure
    from aerofdc.report.pareto import FRONT_COLUMNS, pareto_figure, pareto_table

    def summary(front, chosen):
        return {
            "param_budget": 2_000,
            "folds": [{"fold": 0, "parameters": 1_900, "val_acc": 0.86}],
            "front": [
                {
                    "trial": i,
                    "ratio": 1 - n / 1e4,
                    "parameters": n,
                    "macs": 10 * n,
                    "val_acc": a,
                    "same_net_as": None,
                    "within_budget": n <= 2_000,
                    "chosen": i == chosen,
                }
                for i, (n, a) in enumerate(front)
            ],
        }

    summaries = {
        "l1": summary([(5_000, 0.7), (1_900, 0.5)], chosen=1),
        "taylor": summary([(1_900, 0.55), (800, 0.3), (9_000, 0.8)], chosen=0),
        "random": {"param_budget": 2_000, "folds": [], "front": []},  # a fixed ratio: no study
    }
    table = pareto_table(summaries)
    assert list(table.columns) == list(FRONT_COLUMNS)
    assert list(table.criterion) == ["l1", "l1", "taylor", "taylor", "taylor"]
    assert list(table.parameters[table.criterion == "taylor"]) == [800, 1_900, 9_000]
    assert table.chosen.sum() == 2
    save_figure(pareto_figure(table, summaries), tmp_path / "pareto.png")
    assert (tmp_path / "pareto.png").stat().st_size > 10_000

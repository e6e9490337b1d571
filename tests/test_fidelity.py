"""`make fidelity`: a trial and a full re-training per criterion x ratio, scored on validation
data, their rank correlation per criterion, and a rerun under another trial recipe that re-trains
only the trials."""

from __future__ import annotations

import pandas as pd
import pytest

from aerofdc.config import compose, validate
from aerofdc.studies import fidelity


def test_bad_ratios_are_refused_in_one_line(capsys):
    assert fidelity.main(["--ratios", "0.5", "1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fidelity: error: --ratios:") and "\n" not in err


def test_a_missing_params_file_is_named(tmp_path, capsys):
    assert fidelity.main(["--params", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: no such params file" in capsys.readouterr().err


@pytest.mark.slow  # two criteria x two ratios, each re-trained twice, on the smoke nets
def test_rho_per_criterion_and_a_new_trial_recipe_reruns_the_trials_only(smoke_trained, tmp_path):
    def config(*extra: str):
        return validate(
            compose(
                "smoke",
                [
                    f"paths.data={smoke_trained / 'data'}",
                    f"paths.models={smoke_trained / 'models'}",
                    f"paths.reports={tmp_path / 'reports'}",
                    f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
                    "prune.criteria=[l1,random]",
                    "prune.epochs=2",
                    "tune.epochs=1",
                    *extra,
                ],
            )
        )

    rows = tmp_path / "rows"
    # the picked method's nets and compare's pick are read from the trained run
    (tmp_path / "reports").mkdir()
    pick = smoke_trained / "reports" / "augment_pick.json"
    (tmp_path / "reports" / pick.name).write_text(pick.read_text())
    rho = fidelity.run(config(), [0.5, 0.9], rows)
    assert list(rho.criterion) == ["l1", "random"] and set(rho.ratios) == {2}
    assert rho.spearman_rho.abs().eq(1).all()  # two points rank alike or opposite
    points = pd.read_csv(tmp_path / "reports/prune/fidelity_points.csv")
    assert len(points) == 4 and points.trial_val_acc.between(0, 1).all()
    for _, part in points.groupby("criterion"):  # a higher ratio keeps fewer parameters
        assert part.sort_values("ratio").parameters.is_monotonic_decreasing
    assert (tmp_path / "reports/prune/fidelity.png").stat().st_size > 10_000
    assert len(list(rows.glob("*.json"))) == 8

    again = fidelity.run(config("tune.epochs=2"), [0.5, 0.9], rows)
    assert len(list(rows.glob("*.json"))) == 12  # four new trials, no full re-training
    assert set(again.trial_recipe) == {"2 epochs on 1 of the training windows"}
    table = pd.read_csv(tmp_path / "reports/prune/fidelity.csv")
    assert list(table.trial_recipe.unique()) == ["2 epochs on 1 of the training windows"]

"""`make ablate`: one setting trains fold 0 of each splitter once, is skipped when done, nests
under the parent MLflow run, and the report names each row's factor against the base."""

from __future__ import annotations

import json
import re

import mlflow
import pytest
import yaml

from aerofdc.config import compose, validate
from aerofdc.errors import ConfigError
from aerofdc.report.ablation import ablation_setting, report
from aerofdc.stages import ablate
from aerofdc.studies.ablation import GRID, load_grid, table1_minutes
from aerofdc.studies.ablation import main as ablation_main


@pytest.fixture
def cfg(smoke_run, tmp_path):
    return validate(
        compose(
            "smoke",
            [
                f"paths.data={smoke_run / 'data'}",
                f"ablate.rows={tmp_path / 'rows'}",
                f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
                "train.epochs=1",
                "augment=all_tile",
            ],
        )
    )


def test_a_setting_trains_both_splitters_once_under_its_parent(cfg, tmp_path, monkeypatch):
    mlflow.set_tracking_uri(cfg.tracking.uri)
    mlflow.set_experiment(cfg.tracking.experiment)
    with mlflow.start_run(run_name="ablation") as parent:
        pass
    cfg.tracking.parent_run = parent.info.run_id
    row = ablate.run(cfg)
    assert row["random_train_windows"] != row["grouped_train_windows"]  # two different splits
    children = mlflow.search_runs(filter_string=f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert len(children) == 1
    for splitter in ("random", "grouped"):  # the row's numbers are the run's last epoch
        assert row[f"{splitter}_seconds"] > 0
        for key in ("val_acc", "train_acc"):
            logged = children[f"metrics.{splitter}_{key}"].iloc[0]
            assert logged == pytest.approx(row[f"{splitter}_{key}"]), (splitter, key)

    def no_training(*_args):
        raise AssertionError("a setting that is done must not train again")

    monkeypatch.setattr(ablate, "train_fold0", no_training)
    assert ablate.run(cfg) == row  # read from its row file


def test_the_report_names_each_rows_factor_against_the_base(tmp_path):
    base = ablation_setting(validate(compose("smoke")))
    rows = tmp_path / "rows"
    rows.mkdir()
    other = json.loads(json.dumps(base))
    other["model"]["dropout"], other["train"]["epochs"] = 0.25, 7
    for name, values, acc in (("a", base, 0.5), ("b", other, 0.25)):
        (rows / f"{name}.json").write_text(
            json.dumps(
                {
                    "data": values["data"],
                    "setting": json.dumps(values),
                    "random_val_acc": acc,
                    "grouped_val_acc": acc / 2,
                    "random_train_acc": 0.9,
                    "grouped_train_acc": 0.9,
                    "random_seconds": 3.0,
                    "grouped_seconds": 4.0,
                    "random_train_windows": 80,
                    "grouped_train_windows": 70,
                    "parameters": 100,
                }
            )
        )
    table = report(base, rows, tmp_path / "reports")
    assert table.factor.tolist() == ["base", "model.dropout=0.25, train.epochs=7"]
    md = (tmp_path / "reports" / "ablation.md").read_text()
    assert "| base" in md and "12.5" in md  # grouped 0.25 / 2 in %
    assert (tmp_path / "reports" / "ablation.csv").is_file()


def test_the_grid_is_config_over_table_1():
    grid = load_grid()
    table1 = table1_minutes()
    assert table1 == {"B1_cruise": 151, "B1_free": 327, "B2_lto": 67, "D_cruise": 162, "Y_lto": 295}
    assert f"flights.Y_lto.duration_min={2 * 295}" in grid.flight_sets["table1x2"]
    assert grid.base_data == "table1_stride2" and grid.methods[0] == grid.base_method


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"extra": 1}, "unknown key(s) extra"),
        ({"data_settings": {"x": {"flights": "nope"}}}, "data_settings.x.flights"),
        ({"flight_sets": {"y": {}}}, "flight_sets.y: give `times` or `minutes`"),
    ],
)
def test_a_bad_grid_is_refused_naming_its_key(tmp_path, edit, message):
    raw = yaml.safe_load(GRID.read_text())
    raw.update(edit)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_grid(path)


def test_an_unknown_setting_is_one_line(capsys):
    assert ablation_main(["--data", "nowhere", "--report-only"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ablate: error: --data: nowhere") and "\n" not in err

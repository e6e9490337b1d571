"""`aerofdc calibrate`: the alarm rule chosen again on fault-free logs of another aircraft, its
rates measured as `detect` then finds them, and its bad input refused with nothing written."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
from test_detect import flight_table

from aerofdc.cli import main
from aerofdc.io import sha256_file
from aerofdc.logs.flightlog import write_log
from aerofdc.logs.persistence import GRID, THRESHOLDS


@pytest.fixture
def registered(evaluated) -> str:
    return str(
        evaluated / json.loads((evaluated / "reports/best_model.json").read_text())["pruned"]
    )


def alarm_starts(pred: pd.DataFrame) -> int:
    """False alarms on a fault-free log as alarm_measures counts them: runs of declared faults."""
    alarm = pred.declared.to_numpy() != 0
    return int((alarm & ~np.concatenate([[False], alarm[:-1]])).sum())


def test_calibrate_chooses_within_the_limit_and_detect_finds_its_rate(registered, tmp_path, capsys):
    # another aircraft: synthetic manoeuvres, not the four JSBSim airframes the net was trained on
    logs = [
        write_log(flight_table(600, 10, seed), tmp_path / f"clean{seed}.csv") for seed in (1, 2)
    ]
    out = tmp_path / "calibrated.pt"
    args = ["calibrate", registered, "--out", str(out), "--max-false-alarms-per-hour", "20"]
    assert main([*args, *(f"--log={log}" for log in logs)]) == 0
    printed = capsys.readouterr().out
    meta = torch.load(out, weights_only=True)["metadata"]
    record, rule = meta["calibration"], meta["persistence"]
    assert [log["sha256"] for log in record["logs"]] == [sha256_file(log) for log in logs]
    assert record["hours"] == pytest.approx(2 * 600 / 3600, rel=1e-3)
    assert record["faults_injected"] == 2 * 10  # one per 60 s block of each log
    assert (rule["k"], rule["n"]) in GRID and rule["threshold"] in THRESHOLDS
    after, before = record["after"], record["before"]
    assert {key: after[key] for key in rule} == rule
    assert (
        record["replaced"] == torch.load(registered, weights_only=True)["metadata"]["persistence"]
    )
    if before["false_alarms_per_hour"] <= 20:  # the old rule was a candidate within the limit
        assert after["detection_rate"] >= before["detection_rate"]
    if "no rule keeps to" not in printed:
        assert after["false_alarms_per_hour"] <= 20
    # the rate is over the fault-free logs and the fault-free stretches of their injected copies:
    # detect with the calibrated file raises on the logs no more false alarms than counted
    assert after["false_alarms_per_hour"] == pytest.approx(
        after["false_alarms"] / after["fault_free_hours"], rel=1e-3
    )
    assert (
        after["fault_free_hours"] > 2 * 540 / 3600
    )  # the logs' windows, then those between faults
    alarms = 0
    for log in logs:
        pred = tmp_path / f"{log.stem}.pred.csv"
        assert main(["detect", str(log), "--model", str(out), "--out", str(pred)]) == 0
        alarms += alarm_starts(pd.read_csv(pred))
    assert alarms <= after["false_alarms"]
    assert f"model file {out}" in printed and "after:" in printed


@pytest.mark.parametrize(
    ("case", "culprit"),
    [
        ("short log", "clean.csv: spans 45 s"),
        ("negative limit", "--max-false-alarms-per-hour -1: must be >= 0"),
        ("missing log", "missing.csv"),
        ("missing model", "nowhere.pt: model file not found"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    registered, tmp_path, capsys, case, culprit
):
    log = write_log(flight_table(45 if case == "short log" else 120), tmp_path / "clean.csv")
    out = tmp_path / "calibrated.pt"
    model = str(tmp_path / "nowhere.pt") if case == "missing model" else registered
    args = ["calibrate", model, "--log", str(log), "--out", str(out)]
    if case == "negative limit":
        args += ["--max-false-alarms-per-hour", "-1"]
    if case == "missing log":
        args[3] = str(tmp_path / "missing.csv")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert culprit in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["clean.csv"]

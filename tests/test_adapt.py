"""`aerofdc adapt`: the shipped net fine-tuned on fault-free logs of an aircraft it never saw
answers that aircraft's faults better than before, on logs it was not adapted on; the file
records what it was adapted on; bad input is refused in one line with nothing written."""

import numpy as np
import pytest
import torch
from test_detect import flight_table

from aerofdc.cli import main
from aerofdc.config import compose, validate
from aerofdc.deploy.shipped import MODEL
from aerofdc.io import sha256_file
from aerofdc.logs.calibrate import with_faults
from aerofdc.logs.detect import classify_log, load_detector, log_measures
from aerofdc.logs.flightlog import open_log, write_log
from aerofdc.logs.persistence import GRID, THRESHOLDS, Rule


@pytest.fixture
def clean_logs(tmp_path):
    """Fault-free logs of another aircraft: synthetic manoeuvres, not a JSBSim airframe."""
    return [write_log(flight_table(600, 10, s), tmp_path / f"clean{s}.csv") for s in (1, 2)]


def window_accuracy(model, log_path, seeds: tuple[int, ...]) -> float:
    """Mean window accuracy of `model`'s plain answers (no alarm rule) on `log_path` with
    Table 3 faults injected, once per seed of `seeds`."""
    net, meta = load_detector(str(model))
    inject = validate(compose("cpu")).inject
    accuracy = []
    for seed in seeds:
        faulty, faults = with_faults(open_log(log_path).read(), inject, seed)
        windows, _ = classify_log(faulty, net, meta, Rule())
        accuracy.append(log_measures(windows, faults)[0]["window_accuracy"])
    return float(np.mean(accuracy))


@pytest.mark.slow  # fine-tunes the shipped net for 4 epochs (half a minute)
def test_adapt_learns_an_unseen_aircraft_and_records_what_it_was_adapted_on(
    clean_logs, tmp_path, capsys
):
    out = tmp_path / "adapted.pt"
    args = ["adapt", str(MODEL), "--out", str(out), "--epochs", "4", "--copies", "3"]
    assert main([*args, *(f"--log={log}" for log in clean_logs)]) == 0
    printed = capsys.readouterr().out
    meta = torch.load(out, weights_only=True)["metadata"]
    record, rule = meta["adaptation"], meta["persistence"]
    assert [log["sha256"] for log in record["logs"]] == [sha256_file(log) for log in clean_logs]
    assert record["hours"] == pytest.approx(2 * 600 / 3600, rel=1e-3)
    assert (record["seed"], record["copies"], record["epochs"]) == (1, 3, 4)
    # per log a training share of 450 s less a sample, as it is and 3 times with faults: 420
    # windows each time; the held-out 150 s as it is and with faults: 121 each
    assert record["windows"] == {"train": 2 * 4 * 420, "held_out": 2 * 2 * 121}
    assert (rule["k"], rule["n"]) in GRID and rule["threshold"] in THRESHOLDS
    assert record["epoch_kept"] in (1, 2, 3, 4)  # the shipped weights were beaten
    acc = record["held_out_accuracy"]
    assert acc["after"] >= acc["before"] + 0.1, acc
    assert "held-out window accuracy" in printed and f"model file {out}" in printed
    # a log of the same aircraft it was not adapted on, faults of other seeds (measured: 81.8
    # -> 89.7 % over seeds 98 and 99)
    fresh = write_log(flight_table(600, 10, 9), tmp_path / "fresh.csv")
    before, after = window_accuracy(MODEL, fresh, (98, 99)), window_accuracy(out, fresh, (98, 99))
    assert after >= before + 0.04, (before, after)
    # what the file was trained and chosen on is all it says it is: the shipped net's metadata
    shipped = torch.load(MODEL, weights_only=True)["metadata"]
    assert {k: v for k, v in meta.items() if k not in ("adaptation", "persistence")} == {
        k: v for k, v in shipped.items() if k not in ("adaptation", "persistence")
    }
    assert record["replaced"] == shipped["persistence"]


@pytest.mark.parametrize(
    ("extra", "seconds", "culprit"),
    [
        ([], 200, "clean.csv: spans 200 s; adapt injects one fault per 60 s block"),
        (["--epochs", "0"], 400, "--epochs 0: at least 1"),
        (["--copies", "0"], 400, "--copies 0: at least 1"),
        (["--holdout", "1.5"], 400, "--holdout 1.5: must lie in (0, 1)"),
        (["--max-false-alarms-per-hour", "-1"], 400, "--max-false-alarms-per-hour -1"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(extra, seconds, culprit, tmp_path, capsys):
    log = write_log(flight_table(seconds, 10, 1), tmp_path / "clean.csv")
    out = tmp_path / "adapted.pt"
    assert main(["adapt", str(MODEL), "--log", str(log), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert culprit in err and err.count("\n") == 1, err
    assert not out.exists()


def test_a_log_of_another_format_is_refused(tmp_path, capsys):
    log = tmp_path / "clean.txt"
    log.write_text("a,b\n1,2\n")
    assert main(["adapt", str(MODEL), "--log", str(log), "--out", str(tmp_path / "a.pt")]) == 2
    assert "unknown file type '.txt'" in capsys.readouterr().err
    assert np.array_equal(sorted(p.name for p in tmp_path.iterdir()), ["clean.txt"])

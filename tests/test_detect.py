"""Flight logs and `aerofdc detect`: the format, the unit map, every bad-log case (one message
naming file, column and row; exit status 2; no output), and the round trip
simulate-log -> detect -> evaluate-log."""

import json
import math
from functools import partial

import numpy as np
import pandas as pd
import pytest
import torch
import yaml

from aerofdc.cli import main
from aerofdc.data import signals
from aerofdc.data.faults import N_CLASSES
from aerofdc.data.sdi import label_windows, normalise_rows, sample_windows
from aerofdc.errors import InputError
from aerofdc.logs.detect import (
    alarm_measures,
    classify_log,
    episodes,
    log_measures,
    log_windows,
    piece_windows,
)
from aerofdc.logs.flightlog import LOG_COLUMNS, open_log, read_log, write_log
from aerofdc.logs.persistence import Rule, Span, choose, declare, runs
from aerofdc.nets.modelfile import ModelMeta


def flight_table(seconds=120.0, hz=10.0, seed=0) -> pd.DataFrame:
    """A plausible log: smooth manoeuvres plus noise, in the log format's units."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds + 1e-9, 1 / hz)
    base = {
        "V_mps": 60 + np.sin(t / 20),
        "alpha_deg": 3 + 0.5 * np.sin(t / 7),
        "beta_deg": 0.2 * np.sin(t / 5),
        "p_dps": np.sin(t / 3),
        "q_dps": 0.5 * np.cos(t / 4),
        "r_dps": 0.3 * np.sin(t / 9),
        "psi_deg": (350 + t) % 360,
        "theta_deg": 3 + np.sin(t / 11),
        "phi_deg": 5 * np.sin(t / 13),
        "Gx_g": 0.05 * np.sin(t / 6),
        "Gy_g": 0.02 * np.cos(t / 8),
        "Gz_g": -1 + 0.05 * np.sin(t / 10),
        "x_m": 60 * t,
        "y_m": 5 * t,
        "z_m": -1000 + np.sin(t / 30),
    }
    table = pd.DataFrame(
        {"time_s": t, **{k: v + rng.normal(0, 0.01, len(t)) for k, v in base.items()}}
    )
    return table[list(LOG_COLUMNS)]


@pytest.fixture
def good_log(tmp_path):
    return write_log(flight_table(), tmp_path / "flight.csv")


def detect_fails(capsys, log, *extra, culprit=None):
    """Run detect on a bad input: exit 2, one line on stderr naming the culprit file, no output."""
    out = log.with_name("pred.csv")
    code = main(["detect", str(log), "--model", "no-such-model.pt", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert err.count("\n") == 1 and str(culprit or log) in err
    return err


def test_a_good_log_reads_in_signal_order_and_units(good_log):
    log = read_log(good_log)
    table = flight_table()
    assert log.values.shape == (len(table), 15) and not log.gaps
    np.testing.assert_allclose(log.values[:, signals.COLUMNS.index("Gz_g")], table.Gz_g, rtol=1e-8)


def test_windows_are_stacked_by_the_stack_stage_code_once_a_second(good_log):
    log = read_log(good_log)
    t_end, sdi = log_windows(log)
    assert np.allclose(np.diff(t_end), 1.0) and t_end[0] == pytest.approx(30.0) and len(t_end) == 91
    expected = normalise_rows(sample_windows(log.time_s, log.values, t_end[:3]))
    np.testing.assert_array_equal(sdi[:3], expected)


def test_a_map_renames_and_converts_units(tmp_path):
    table = flight_table()
    theirs = pd.DataFrame(
        {
            "t_ms": table.time_s * 1000,
            "TAS_kt": table.V_mps / (1852 / 3600),
            "AOA_rad": np.radians(table.alpha_deg),
            "north_ft": table.x_m / 0.3048,
            "az_up": -table.Gz_g * 9.80665,
            "extra": 1.0,
            **{
                c: table[c]
                for c in LOG_COLUMNS
                if c not in ("time_s", "V_mps", "alpha_deg", "x_m", "Gz_g")
            },
        }
    )
    theirs.to_csv(tmp_path / "theirs.csv", index=False)
    (tmp_path / "map.yaml").write_text(
        yaml.safe_dump(
            {
                "columns": {
                    "time_s": {"from": "t_ms", "unit": "ms"},
                    "V_mps": {"from": "TAS_kt", "unit": "kt"},
                    "alpha_deg": {"from": "AOA_rad", "unit": "rad"},
                    "x_m": {"from": "north_ft", "unit": "ft"},
                    "Gz_g": {"from": "az_up", "unit": "m/s2", "sign": -1},
                }
            }
        )
    )
    mapped = read_log(tmp_path / "theirs.csv", tmp_path / "map.yaml")
    direct = read_log(write_log(table, tmp_path / "ours.parquet"))
    np.testing.assert_allclose(mapped.time_s, direct.time_s, rtol=1e-9)
    np.testing.assert_allclose(mapped.values, direct.values, rtol=1e-7, atol=1e-9)


def test_missing_and_misspelt_columns(capsys, tmp_path):
    table = flight_table().rename(columns={"beta_deg": "beta_dge"})
    err = detect_fails(capsys, write_log_raw(table, tmp_path / "misspelt.csv"))
    assert "column beta_deg missing (did you mean 'beta_dge'?)" in err
    err = detect_fails(
        capsys, write_log_raw(flight_table().drop(columns=["z_m"]), tmp_path / "missing.csv")
    )
    assert "column z_m missing" in err


def write_log_raw(table, path):
    table.to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    "cell,what",
    [
        ("nan", "NaN or inf"),
        ("inf", "NaN or inf"),
        ("abc", "not a number: 'abc'"),
        ("", "not a number: ''"),
    ],
)
def test_bad_cells_name_column_and_row(capsys, tmp_path, cell, what):
    table = flight_table().astype({"q_dps": object})
    table.loc[41, "q_dps"] = cell
    err = detect_fails(capsys, write_log_raw(table, tmp_path / "cells.csv"))
    assert "column q_dps, row 42" in err and what in err


def test_time_must_increase(capsys, tmp_path):
    table = flight_table()
    table.loc[100, "time_s"] = table.time_s[99]
    err = detect_fails(capsys, write_log_raw(table, tmp_path / "time.csv"))
    assert "column time_s, row 101" in err and "does not increase" in err


def test_gaps_fail_unless_allowed_then_their_windows_are_skipped(capsys, tmp_path):
    table = flight_table(seconds=200)
    table = table[(table.time_s < 100) | (table.time_s > 103)].reset_index(drop=True)
    log_file = write_log_raw(table, tmp_path / "gap.csv")
    err = detect_fails(capsys, log_file)
    assert "column time_s, row" in err and "gap after 99.9 s" in err and "max_gap_s = 2 s" in err
    log = read_log(log_file, allow_gaps=True)
    assert log.gaps == [(pytest.approx(99.9), pytest.approx(103.1))]
    t_end, _ = log_windows(log)
    assert not ((t_end - 30 < 103.1) & (t_end > 99.9)).any() and t_end.max() == pytest.approx(200)
    assert read_log(log_file, max_gap_s=5.0).gaps == []


def test_slow_and_short_logs(capsys, tmp_path):
    err = detect_fails(
        capsys,
        write_log_raw(flight_table(seconds=600, hz=0.5), tmp_path / "slow.csv"),
        "--max-gap-s",
        "5",
    )
    assert "column time_s" in err and "0.5 Hz is under 1 Hz" in err
    err = detect_fails(capsys, write_log_raw(flight_table(seconds=20), tmp_path / "short.csv"))
    assert "spans 20 s" in err and "shorter than one 30 s window" in err


def test_unknown_units_and_keys_in_the_map(capsys, good_log, tmp_path):
    bad_unit = tmp_path / "units.yaml"
    bad_unit.write_text("columns:\n  V_mps: {from: V_mps, unit: mph}\n")
    err = detect_fails(capsys, good_log, "--map", str(bad_unit), culprit=bad_unit)
    assert str(bad_unit) in err and "columns.V_mps: unknown unit 'mph'" in err and "kt" in err
    bad_key = tmp_path / "keys.yaml"
    bad_key.write_text("columns:\n  airspeed: V_mps\n")
    assert "columns.airspeed: not a log-format column" in main_err(capsys, good_log, bad_key)


def main_err(capsys, log, map_file):
    assert main(["detect", str(log), "--map", str(map_file), "--model", "x.pt"]) == 2
    return capsys.readouterr().err


def test_a_missing_model_is_named(capsys, good_log):
    assert main(["detect", str(good_log), "--model", "nowhere/model.pt"]) == 2
    assert "nowhere/model.pt: model file not found" in capsys.readouterr().err
    assert not good_log.with_name("flight.pred.csv").exists()


def test_episodes_are_runs_of_one_fault_case():
    windows = pd.DataFrame(
        {"t_end_s": np.arange(30.0, 40.0), "case": [0, 4, 4, 4, 0, 0, 7, 7, 0, 4]}
    )
    found = episodes(windows)
    assert found[["case", "start_s", "end_s", "windows"]].values.tolist() == [
        [4, 31, 33, 3],
        [7, 36, 37, 2],
        [4, 39, 39, 1],
    ]
    assert found.sensors.iloc[1] == "Gx,Gy,Gz"


def test_measures_count_detections_delays_false_alarms_and_isolation():
    t = np.arange(30.0, 400.0)
    faults = pd.DataFrame(
        {"fault_id": [0, 1], "case": [2, 8], "start_s": [100.0, 250.0], "end_s": [140.0, 280.0]}
    )
    case = np.zeros(len(t), dtype=int)
    case[(t >= 105) & (t < 150)] = 2  # alpha drift seen 5 s after onset
    case[(t >= 255) & (t < 290)] = (
        6  # gyro noise taken for a gyro drift: missed, but the right sensors
    )
    case[(t >= 350) & (t < 353)] = 1  # one false alarm on a clean stretch
    summary, per_fault = log_measures(pd.DataFrame({"t_end_s": t, "case": case}), faults)
    assert per_fault.detected.tolist() == [True, False] and per_fault.delay_s.iloc[
        0
    ] == pytest.approx(5.0)
    assert summary["false_alarms"] == 1 and summary["detection_rate"] == 0.5
    assert summary["false_alarms_per_hour"] == pytest.approx(1 / summary["fault_free_hours"])
    assert summary["isolation_accuracy"] == pytest.approx(1.0)
    # windows ending 102-168 s hold 2 s of the alpha drift, 252-308 s of the gyro drift: right
    # are the 45 alpha-drift answers and the 246 - 3 fault-free windows answered no fault
    truth = label_windows(t, faults, 30.0, 2.0).case.to_numpy()
    assert (truth == 2).sum() == 67 and (truth == 8).sum() == 57
    assert summary["window_accuracy"] == pytest.approx((45 + 243) / 370)


def test_persistence_declares_a_fault_after_k_of_n_windows_within_a_run():
    case = np.array([0, 3, 3, 3, 0, 0, 5, 0, 5, 5])
    run = np.array([1, 1, 1, 1, 1, 1, 1, 1, 2, 2])  # a gap before the ninth window
    assert declare(case, run, 2, 3).tolist() == [0, 0, 3, 3, 3, 0, 0, 0, 0, 5]
    assert declare(case, run, 1, 1).tolist() == case.tolist()
    assert runs(np.array([30.0, 31, 32, 40, 41]), 1.0).tolist() == [1, 1, 1, 2, 2]
    with pytest.raises(ValueError, match="k <= n"):
        declare(case, run, 4, 3)


def _span(case: np.ndarray, confidence: np.ndarray, t: np.ndarray, faults: pd.DataFrame) -> Span:
    """A validation span whose windows answer `case`: a fault answer with probability
    `confidence`, the rest on no fault."""
    probs = np.zeros((len(t), N_CLASSES))
    probs[:, 0] = np.where(case > 0, 1 - confidence, 1.0)
    probs[np.arange(len(t)), case] += np.where(case > 0, confidence, 0.0)
    truth = label_windows(t, faults)
    return probs, runs(t, 1.0), partial(alarm_measures, t_end=t, truth=truth, faults=faults)


def test_the_rule_is_the_one_that_detects_most_within_the_false_alarm_limit():
    t = np.arange(30.0, 3630.0)  # an hour of windows
    faults = pd.DataFrame({"fault_id": [0], "case": [2], "start_s": [1000.0], "end_s": [1040.0]})
    case = np.zeros(len(t), dtype=int)
    case[(t >= 1003) & (t < 1060)] = 2
    case[::300] = 7  # a stray answer every 5 minutes: 12 false alarms an hour when taken raw
    sure = np.full(len(t), 0.99)
    rule, table = choose([_span(case, sure, t, faults)])
    raw = table[(table.k == 1) & (table.n == 1) & (table.threshold == 0)].iloc[0]
    assert raw.false_alarms_per_hour > 10
    assert rule == Rule(2, 2, 0.0)  # the quickest vote that ignores strays, no threshold needed
    assert table.chosen.sum() == 1 and table[table.chosen].detection_rate.iloc[0] == 1.0
    # strays the net is unsure of (P(fault) 0.6) are what a threshold removes: the raw answers
    # above the lowest threshold that does detect the fault a window earlier than any vote
    unsure = np.where(case == 7, 0.6, 0.99)
    rule, _ = choose([_span(case, unsure, t, faults)])
    assert rule == Rule(1, 1, 0.8)


def test_between_rules_as_quick_the_one_with_fewer_false_alarms_wins():
    t = np.arange(30.0, 7230.0)  # two hours of windows
    faults = pd.DataFrame({"fault_id": [0], "case": [2], "start_s": [1000.0], "end_s": [1040.0]})
    case = np.zeros(len(t), dtype=int)
    case[(t >= 1003) & (t < 1060)] = 2
    case[4000] = 7  # one stray: within the limit, but a threshold above 0.85 removes it
    rule, table = choose([_span(case, np.where(case == 7, 0.85, 0.99), t, faults)])
    raw = table[(table.k == 1) & (table.n == 1) & (table.threshold == 0)].iloc[0]
    assert 0 < raw.false_alarms_per_hour <= 1 and raw.detection_rate == 1.0
    assert rule == Rule(1, 1, 0.86)  # as quick as the raw answers, with no false alarm


def test_the_threshold_turns_unsure_fault_answers_into_no_fault():
    probs = np.array([[0.5, 0.4, 0.1], [0.05, 0.9, 0.05], [0.3, 0.3, 0.4]])
    probs = np.pad(probs, ((0, 0), (0, N_CLASSES - 3)))
    assert Rule().answers(probs).tolist() == [0, 1, 2]
    assert Rule(threshold=0.8).answers(probs).tolist() == [0, 1, 0]
    with pytest.raises(ValueError, match="threshold"):
        Rule(threshold=1.0)
    meta = ModelMeta("all_tile", 32, 0.4, 0.2, persistence={"k": 3, "n": 5})
    assert Rule.of(meta) == Rule(3, 5, 0.0)  # a model file from before the threshold


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    log, labels = folder / "B1_cruise_seed7.csv", folder / "B1_cruise_seed7.labels.csv"
    assert (
        main(
            [
                "simulate-log",
                "--flight",
                "B1_cruise",
                "--profile",
                "smoke",
                "--minutes",
                "4",
                "--seed",
                "7",
                "--out",
                str(log),
            ]
        )
        == 0
    )
    return log, labels


def test_simulate_log_writes_the_log_format_and_true_labels(simulated):
    log_file, labels_file = simulated
    assert list(pd.read_csv(log_file, nrows=1).columns) == list(LOG_COLUMNS)
    log = read_log(log_file)
    labels = pd.read_csv(labels_file)
    assert len(labels) == len(log.time_s) and set(labels.columns) == {"time_s", "case", "fault_id"}
    assert labels.case.max() > 0 and log.time_s[-1] == pytest.approx(240, abs=1)


def test_round_trip_simulated_log_detect_and_evaluate(
    simulated, evaluated, capsys, tmp_path, monkeypatch
):
    log_file, labels_file = simulated
    model = json.loads((evaluated / "reports" / "best_model.json").read_text())["pruned"]
    model = str(evaluated / model)
    pred = tmp_path / "pred.csv"
    assert main(["detect", str(log_file), "--model", model, "--out", str(pred)]) == 0
    printed = capsys.readouterr().out
    assert "windows/s" in printed
    windows = pd.read_csv(pred)
    assert list(windows.columns) == ["t_end_s", "case", "declared", *[f"p{c}" for c in range(10)]]
    assert len(windows) == 211 and np.allclose(
        windows[[f"p{c}" for c in range(10)]].sum(axis=1), 1, atol=1e-4
    )
    measures = tmp_path / "measures.json"
    assert (
        main(
            [
                "evaluate-log",
                str(log_file),
                str(labels_file),
                "--model",
                model,
                "--out",
                str(measures),
            ]
        )
        == 0
    )
    summary = json.loads(measures.read_text())
    assert summary["windows"] == 211 and summary["faults"] >= 3
    assert math.isfinite(summary["windows_per_s"])
    # the registered best pruned net, by MLflow URI, gives the same answers as its file
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{evaluated / 'mlflow.db'}")
    by_uri = tmp_path / "by_uri.csv"
    assert (
        main(
            [
                "detect",
                str(log_file),
                "--model",
                "models:/aerofdc-vgg16-fdc@best",
                "--out",
                str(by_uri),
            ]
        )
        == 0
    )
    pd.testing.assert_frame_equal(pd.read_csv(by_uri), windows)
    # the model file's persistence rule applies unless --k/--n override it
    rule = torch.load(model, weights_only=True)["metadata"]["persistence"]
    assert set(rule) == {"k", "n", "threshold"} and 1 <= rule["k"] <= rule["n"]
    raw = tmp_path / "raw.csv"
    assert (
        main(["detect", str(log_file), "--model", model, "--out", str(raw), "--k", "1", "--n", "1"])
        == 0
    )
    raw_windows = pd.read_csv(raw)
    assert (raw_windows.declared == raw_windows.case).all()
    assert main(["detect", str(log_file), "--model", model, "--k", "3"]) == 2
    assert "--k and --n" in capsys.readouterr().err
    # --threshold: a window names a fault only at P(fault) = 1 - p0 of at least T
    sure = tmp_path / "sure.csv"
    args = ["detect", str(log_file), "--model", model, "--out", str(sure)]
    assert main([*args, "--threshold", "0.99"]) == 0
    sure_windows = pd.read_csv(sure)
    assert (sure_windows.case[1 - sure_windows.p0 < 0.99] == 0).all()
    assert (sure_windows.case > 0).sum() <= (raw_windows.case > 0).sum()
    assert main([*args, "--threshold", "1.5"]) == 2
    assert "--threshold 1.5" in capsys.readouterr().err


@pytest.mark.parametrize("content", ["text", "foreign pickle", "other widths"])
def test_a_file_that_is_not_a_model_is_one_line_and_exit_2(capsys, good_log, tmp_path, content):
    from aerofdc.nets.model import build_vgg16_fdc
    from aerofdc.nets.modelfile import ModelMeta, save_model_file

    bad = tmp_path / "bad.pt"
    if content == "text":
        bad.write_text("not a model\n")
    elif content == "foreign pickle":
        torch.save({"weights": torch.zeros(3)}, bad)
    else:
        save_model_file(bad, build_vgg16_fdc(width=0.0625), ModelMeta("all_tile", 32, 0.449, 0.226))
        payload = torch.load(bad, weights_only=True)
        payload["conv_widths"] = [w * 2 for w in payload["conv_widths"]]
        torch.save(payload, bad)
    assert main(["detect", str(good_log), "--model", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"aerofdc detect: error: {bad}: ") and err.count("\n") == 1
    assert not good_log.with_name("flight.pred.csv").exists()


def test_a_csv_with_a_byte_order_mark_reads_as_without(good_log, tmp_path):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + good_log.read_bytes())
    np.testing.assert_array_equal(read_log(bom).values, read_log(good_log).values)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_log_read_in_pieces_gives_the_windows_and_answers_of_the_whole(tmp_path, suffix):
    from aerofdc.nets.model import build_vgg16_fdc

    table = flight_table(seconds=300, seed=3)
    table = table[(table.time_s < 150) | (table.time_s > 153)].reset_index(drop=True)  # a gap
    path = write_log(table, tmp_path / f"flight{suffix}")
    whole = read_log(path, allow_gaps=True)
    # 137-row pieces: window ends, gaps and the carried-over samples fall across piece edges
    opened = open_log(path, allow_gaps=True, chunk_rows=137)
    pieces = list(opened.pieces())
    assert len(pieces) == -(-len(table) // 137) and opened.rows == len(table)
    assert opened.gaps == whole.gaps
    np.testing.assert_array_equal(np.concatenate([p.time_s for p in pieces]), whole.time_s)
    t_end, sdi = log_windows(whole)
    streamed = list(piece_windows(opened.pieces(), opened.gaps))
    np.testing.assert_array_equal(np.concatenate([t for t, _ in streamed]), t_end)
    np.testing.assert_allclose(np.concatenate([s for _, s in streamed]), sdi, atol=1e-12)
    torch.manual_seed(0)
    net, meta = build_vgg16_fdc(width=0.0625).eval(), ModelMeta("all_tile", 32, 0.449, 0.226)
    in_memory, _ = classify_log(whole, net, meta)
    from_disk, _ = classify_log(opened, net, meta)
    pd.testing.assert_frame_equal(in_memory, from_disk, atol=1e-6)


def test_errors_in_a_later_piece_name_the_files_row(capsys, tmp_path):
    table = flight_table(seconds=120).astype({"q_dps": object})
    table.loc[1000, "q_dps"] = "abc"
    path = write_log_raw(table, tmp_path / "late.csv")
    with pytest.raises(InputError, match="column q_dps, row 1001: not a number: 'abc'"):
        open_log(path, chunk_rows=137)
    table = flight_table(seconds=120)
    table.loc[137, "time_s"] = table.time_s[136]  # the first row of the second piece
    path = write_log_raw(table, tmp_path / "edge.csv")
    with pytest.raises(InputError, match=r"column time_s, row 138: time 13.6 s does not increase"):
        open_log(path, chunk_rows=137)

"""Bad input to the installed `aerofdc` command, run as a process: each case is refused with one
line on stderr naming the culprit, exit status 2, and every file it could have written (an
earlier prediction file among them) byte-identical afterwards, no temporary file left. The
configs' cases are in tests/test_config.py (the stage scripts under Hydra)."""

from __future__ import annotations

import os
import pickle
import resource
import signal
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from conftest import AEROFDC
from test_detect import flight_table

from aerofdc.logs.flightlog import LOG_COLUMNS, write_log
from aerofdc.nets.model import build_vgg16_fdc
from aerofdc.nets.modelfile import ModelMeta, save_model_file

pytestmark = pytest.mark.slow  # a process per case: seconds each, torch imports for model files

EARLIER = b"an earlier run's predictions\n"


@dataclass
class Case:
    args: list[str]  # after `aerofdc`
    culprit: str  # the file or flag the message names
    says: str  # a part of the message
    env: dict[str, str] | None = None
    file_limit: int | None = None  # bytes (ulimit -f): a full disk


def csv_log(folder: Path, name: str, text: str | bytes) -> Path:
    path = folder / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def good_csv() -> str:
    return flight_table().to_csv(index=False)


def header_with(old: str, new: str) -> str:
    lines = good_csv().splitlines(keepends=True)
    return lines[0].replace(old, new) + "".join(lines[1:])


def cell(row: int, column: str, value: str) -> str:
    table = flight_table().astype({column: object})
    table.loc[row - 1, column] = value
    return table.to_csv(index=False)


def detect_log(name: str, text: str | bytes, says: str) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        log = csv_log(folder, name, text)
        return Case(["detect", str(log), "--out", "pred.csv"], str(log), says)

    return case


def with_map(yaml_text: str | None, says: str) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        log = write_log(flight_table(), folder / "flight.csv")
        map_file = folder / "map.yaml"
        if yaml_text is not None:
            map_file.write_text(yaml_text)
        args = ["detect", str(log), "--map", str(map_file), "--out", "pred.csv"]
        return Case(args, str(map_file), says)

    return case


def model_file(folder: Path) -> Path:
    path = folder / "model.pt"
    save_model_file(path, build_vgg16_fdc(width=0.0625), ModelMeta("all_tile", 32, 0.449, 0.226))
    return path


class RunsCode:
    """Unpickling this runs a shell command: a model file must never be unpickled so."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def bad_model(make: Callable[[Path], Path], says: str, **kw) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        log = write_log(flight_table(), folder / "flight.csv")
        model = make(folder)
        args = ["detect", str(log), "--model", str(model), "--out", "pred.csv"]
        return Case(args, str(model), says, **kw)

    return case


def truncated(folder: Path) -> Path:
    path = model_file(folder)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return path


def code_running(folder: Path, via_torch: bool) -> Path:
    path = folder / "evil.pt"
    payload = RunsCode(folder / "ran")
    if via_torch:
        torch.save(payload, path)
    else:
        path.write_bytes(pickle.dumps(payload))
    return path


def other_widths(folder: Path) -> Path:
    path = model_file(folder)
    payload = torch.load(path, weights_only=True)
    payload["conv_widths"] = [w * 2 for w in payload["conv_widths"]]
    torch.save(payload, path)
    return path


def other_format(folder: Path) -> Path:
    path = model_file(folder)
    payload = torch.load(path, weights_only=True)
    payload["format"] = "aerofdc-model/99"
    torch.save(payload, path)
    return path


def foreign(folder: Path) -> Path:
    path = folder / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    return path


def text_model(folder: Path) -> Path:
    path = folder / "notes.pt"
    path.write_text("not a model\n")
    return path


def registry_uri(folder: Path) -> Case:
    log = write_log(flight_table(), folder / "flight.csv")
    uri = "models:/no-such-model@best"
    env = {"MLFLOW_TRACKING_URI": f"sqlite:///{folder / 'mlflow.db'}"}
    args = ["detect", str(log), "--model", uri, "--out", "pred.csv"]
    return Case(args, uri, "cannot be loaded from MLflow", env=env)


def labels(text: str | None, says: str) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        log = write_log(flight_table(), folder / "flight.csv")
        file = folder / "labels.csv"
        if text is not None:
            file.write_text(text)
        args = ["evaluate-log", str(log), str(file), "--model", "x.pt", "--out", "pred.csv"]
        return Case(args, str(file), says)

    return case


def flags(extra: list[str], culprit: str, says: str) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        log = write_log(flight_table(), folder / "flight.csv")
        model = model_file(folder)
        args = ["detect", str(log), "--model", str(model), "--out", "pred.csv", *extra]
        return Case(args, culprit, says)

    return case


def out_under_a_file(folder: Path) -> Case:
    log = write_log(flight_table(), folder / "flight.csv")
    (folder / "a_file").write_text("x")
    out = folder / "a_file" / "pred.csv"
    return Case(["detect", str(log), "--out", str(out)], str(out), "is a file, not a folder")


def full_disk(folder: Path) -> Case:
    log = write_log(flight_table(), folder / "flight.csv")
    model = model_file(folder)
    args = ["detect", str(log), "--model", str(model), "--out", "pred.csv"]
    return Case(args, "pred.csv", "File too large", file_limit=len(EARLIER))


def cpu_profile_flight(flight: str, profile: str, says: str) -> Callable[[Path], Case]:
    def case(folder: Path) -> Case:
        args = ["simulate-log", "--flight", flight, "--profile", profile, "--out", "pred.csv"]
        return Case(args, flight if "flight" in says else profile, says)

    return case


SIGNALS = ",".join(LOG_COLUMNS)
CASES: dict[str, Callable[[Path], Case]] = {
    # flight logs
    "missing log": lambda f: Case(["detect", "nowhere.csv"], "nowhere.csv", "flight log not found"),
    "unknown suffix": detect_log("flight.txt", "a,b\n", "unknown file type '.txt'"),
    "empty file": detect_log("flight.csv", "", "cannot be read as csv"),
    "header only": detect_log("flight.csv", SIGNALS + "\n", "shorter than one 30 s window"),
    "binary file": detect_log("flight.csv", bytes(range(256)) * 8, "cannot be read as csv"),
    "corrupt parquet": detect_log("flight.parquet", b"PAR1 torn PAR1", "cannot be read as parquet"),
    "ragged row": detect_log("flight.csv", good_csv() + "1,2\n" + "1," * 20 + "\n", "line"),
    "duplicated column": detect_log(
        "flight.csv", header_with("q_dps", "p_dps"), "column p_dps more than once"
    ),
    "misspelt column": detect_log(
        "flight.csv", header_with("beta_deg", "beta_dge"), "did you mean 'beta_dge'?"
    ),
    "missing column": detect_log(
        "flight.csv", flight_table().drop(columns=["z_m"]).to_csv(index=False), "column z_m"
    ),
    "NaN cell": detect_log("flight.csv", cell(42, "q_dps", "nan"), "column q_dps, row 42"),
    "inf cell": detect_log("flight.csv", cell(7, "V_mps", "inf"), "column V_mps, row 7"),
    "text cell": detect_log("flight.csv", cell(3, "phi_deg", "abc"), "not a number: 'abc'"),
    "empty cell": detect_log("flight.csv", cell(9, "x_m", ""), "column x_m, row 9"),
    "time not increasing": detect_log(
        "flight.csv", cell(101, "time_s", "9.9"), "does not increase"
    ),
    "gap": detect_log(
        "flight.csv",
        flight_table()[lambda t: (t.time_s < 50) | (t.time_s > 60)].to_csv(index=False),
        "gap after",
    ),
    "slow log": detect_log(
        "flight.csv", flight_table(seconds=600, hz=0.4).to_csv(index=False), "under 1 Hz"
    ),
    "short log": detect_log(
        "flight.csv", flight_table(seconds=20).to_csv(index=False), "shorter than one 30 s window"
    ),
    # column maps
    "missing map": with_map(None, "map file not found"),
    "map not YAML": with_map("columns: [unclosed\n", "not valid YAML"),
    "map without columns": with_map("rename: {V_mps: TAS}\n", "needs a `columns:` mapping"),
    "map unknown unit": with_map("columns:\n  V_mps: {from: V_mps, unit: mph}\n", "unknown unit"),
    "map unknown column": with_map("columns:\n  airspeed: V_mps\n", "not a log-format column"),
    "map sign not 1 or -1": with_map(
        "columns:\n  Gz_g: {from: Gz_g, sign: 2}\n", "sign must be 1 or -1"
    ),
    # model files
    "missing model": flags(["--model", "nowhere/model.pt"], "nowhere/model.pt", "not found"),
    "text as model": bad_model(text_model, "not a readable model file"),
    "truncated model": bad_model(truncated, "not a readable model file"),
    "code-running pickle": bad_model(lambda f: code_running(f, False), "not a readable model"),
    "code-running torch.save": bad_model(lambda f: code_running(f, True), "not a readable model"),
    "foreign pickle": bad_model(foreign, "not an aerofdc model file"),
    "other format version": bad_model(other_format, "not an aerofdc model file"),
    "state dict of other widths": bad_model(other_widths, "a damaged model file"),
    "bad models:/ URI": registry_uri,
    # labels (evaluate-log)
    "missing labels": labels(None, "labels file not found"),
    "empty labels": labels("", "cannot be read as csv"),
    "labels without fault_id": labels("time_s,case\n0,0\n", "column fault_id missing"),
    "labels with text": labels("time_s,case,fault_id\n0,x,1\n", "column case"),
    # options, outputs, the machine
    "--k without --n": flags(["--k", "3"], "--k and --n", "give both"),
    "--threshold above 1": flags(["--threshold", "1.5"], "--threshold 1.5", ""),
    "unknown option": flags(["--bogus"], "--bogus", "unrecognized arguments"),
    "--k not a number": flags(["--k", "three", "--n", "5"], "--k", "invalid int value"),
    "output under a file": out_under_a_file,
    "full disk": full_disk,
    "unknown flight": cpu_profile_flight("Z_cruise", "cpu", "unknown flight"),
    "unknown profile": cpu_profile_flight("B1_cruise", "no_such_profile", "no_such_profile"),
}


def test_at_least_30_distinct_cases():
    assert len(CASES) >= 30


@pytest.mark.parametrize("name", list(CASES))
def test_refused_in_one_line_with_exit_2_and_nothing_changed(name, tmp_path):
    case = CASES[name](tmp_path)
    earlier = tmp_path / "pred.csv"
    earlier.write_bytes(EARLIER)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}

    def limit_file_size() -> None:  # in the child: writes past the limit fail (EFBIG)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        limit = case.file_limit or resource.RLIM_INFINITY
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = subprocess.run(
        [str(AEROFDC), *case.args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **(case.env or {})},
        preexec_fn=limit_file_size if case.file_limit else None,
        check=False,
    )
    err = done.stderr
    assert done.returncode == 2, err
    assert err.count("\n") == 1 and err.startswith("aerofdc"), err
    assert case.culprit in err and case.says in err, err
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    left = {p for p in after if p not in before and p.name not in ("mlflow.db",)}
    assert not left, f"files left: {left}"
    assert {p: after[p] for p in before} == before
    assert not (tmp_path / "ran").exists()  # the code-running pickles never ran

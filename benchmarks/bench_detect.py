"""Benchmark of `aerofdc detect` at length on this machine (run: `make bench`).

A simulated D_cruise flight (JSBSim, the smoke profile's sensors at 20 Hz), fault-injected,
is resampled to 100 Hz and played forwards and backwards until it lasts 1 hour and 10 hours
(360,000 and 3.6 M rows), written as CSV logs; `aerofdc detect` (the installed command, one
process per log) classifies each with a model file of the cpu profile's size (the registered
net where reports/best_model.json names one, else an untrained net of that width: the speed is
the same). Prints, per log, its rows and size, the windows and the windows per second detect
reports (reading, stacking, classification), the wall time, and the process's peak resident
memory; then the memory a further log hour costs. detect reads a log in pieces
(aerofdc.logs.flightlog.CHUNK_ROWS rows), so the peak should not grow with the log's length.
`--quick`: logs of 3 and 6 minutes, to check that the benchmark runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc.config import compose, validate
from aerofdc.data import signals
from aerofdc.data.faults import inject, plan_faults
from aerofdc.logs.flightlog import LOG_COLUMNS, write_log
from aerofdc.nets.model import build_vgg16_fdc
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.sim.simulate import flight_seed, fly

HZ = 100.0
AEROFDC = Path(sys.executable).with_name("aerofdc")
# the child's peak resident set (ru_maxrss, KiB on Linux) is read by a fresh parent per run, so
# one run's peak never hides another's
PEAK = (
    "import resource, subprocess, sys; done = subprocess.run(sys.argv[1:]); "
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, done.returncode)"
)


def flight(minutes: float) -> pd.DataFrame:
    """A fault-injected D_cruise flight of `minutes`, in the log format."""
    cfg = validate(compose("smoke"))
    spec = dataclasses.replace(cfg.flights["D_cruise"], duration_min=minutes)
    table = fly("D_cruise", spec, cfg.aircraft["D"], cfg.simulate, 0).table
    rng = flight_seed(1, "D_cruise")
    plan = plan_faults(float(table.time_s.iloc[-1]), 60.0, 10.0, rng)
    return inject(table, plan, rng)[list(LOG_COLUMNS)]


def played(base: pd.DataFrame, hours: float) -> pd.DataFrame:
    """`base` resampled to HZ and played forwards, backwards, forwards ... for `hours` (the
    values continuous at every turn)."""
    t = base[signals.TIME_COLUMN].to_numpy()
    period = t[-1] - t[0]
    out_t = np.arange(0.0, hours * 3600.0, 1.0 / HZ)
    phase = np.mod(out_t, 2 * period)
    at = t[0] + np.where(phase <= period, phase, 2 * period - phase)
    columns = {signals.TIME_COLUMN: out_t}
    for c in signals.COLUMNS:
        columns[c] = np.interp(at, t, base[c].to_numpy())
    return pd.DataFrame(columns)


def model_file(folder: Path) -> tuple[Path, str]:
    """The registered net's file, else an untrained cpu-width net saved in `folder`."""
    best = Path("reports/best_model.json")
    if best.is_file():
        pruned = Path(json.loads(best.read_text())["pruned"])
        if pruned.is_file():
            return pruned, f"the registered net ({pruned})"
    cfg = validate(compose("cpu"))
    net = build_vgg16_fdc(width=cfg.model.width, arch=cfg.model.arch)
    path = folder / "untrained.pt"
    save_model_file(path, net, ModelMeta.of(cfg, "all_repeat"))
    return path, f"an untrained cpu-profile net ({cfg.model.arch}, width {cfg.model.width})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the smallest size (a check)")
    args = parser.parse_args()
    hours = (0.05, 0.1) if args.quick else (1.0, 10.0)
    base = flight(3.0 if args.quick else 20.0)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        model, which = model_file(folder)
        print(f"detect at {HZ:g} Hz (CSV logs of a resampled D_cruise flight) with {which}")
        peaks = []
        for h in hours:
            log = write_log(played(base, h), folder / f"flight_{h:g}h.csv")
            started = time.perf_counter()
            command = [str(AEROFDC), "detect", str(log), "--model", str(model)]
            done = subprocess.run(
                [sys.executable, "-c", PEAK, *command, "--out", str(folder / "pred.csv")],
                capture_output=True,
                text=True,
                check=False,
            )
            wall = time.perf_counter() - started
            peak_kib, code = (int(v) for v in done.stdout.split()[-2:])
            said = re.search(r"(\d+) windows .*: ([\d,]+) windows/s", done.stdout)
            if code != 0 or said is None:
                sys.exit(f"bench_detect: detect failed on {log}:\n{done.stdout}{done.stderr}")
            rows = int(h * 3600 * HZ)
            peaks.append(peak_kib / 1024)
            print(
                f"  {h:5g} h {rows:>10,} rows {log.stat().st_size / 1e6:8.1f} MB: "
                f"{int(said.group(1)):>7,} windows, {said.group(2):>7} windows/s, "
                f"{wall:6.1f} s wall, peak {peak_kib / 1024:6.0f} MiB"
            )
            log.unlink()
        per_hour = (peaks[1] - peaks[0]) / (hours[1] - hours[0])
        print(f"  peak memory per further log hour: {per_hour:+.1f} MiB")


if __name__ == "__main__":
    main()

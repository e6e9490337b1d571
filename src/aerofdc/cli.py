"""The `aerofdc` command: detect faults on a flight log, write simulated logs, score a log.

    aerofdc detect LOG [--model MODEL] [--map MAP.yaml] [--out PRED.csv] [--allow-gaps]
                   [--k K --n N]
    aerofdc simulate-log --flight B1_cruise --out LOG.csv [--labels LABELS.csv] [--seed 1]
    aerofdc evaluate-log LOG LABELS [--model MODEL] [--out MEASURES.json]
    aerofdc calibrate MODEL --log CLEAN [--log CLEAN ...] --out NEW [--max-false-alarms-per-hour 1]
    aerofdc adapt MODEL --log CLEAN [--log CLEAN ...] --out NEW [--epochs 8] [--copies 4]
    aerofdc export MODEL --out DIR [--int8] [--data data]
    aerofdc ui [--port 5000] [--params params.yaml]

Bad input (a log, map, labels or model file) ends the command with one line naming the file,
column and row, exit status 2, and no output file written.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import pandas as pd

from aerofdc.data import signals
from aerofdc.errors import ConfigError, InputError
from aerofdc.io import atomic_file
from aerofdc.logs.flightlog import MAX_GAP_S, LogFile, open_log, write_log

if TYPE_CHECKING:
    from aerofdc.config import Config


def _open(args: argparse.Namespace) -> LogFile:
    return open_log(args.log, args.map, max_gap_s=args.max_gap_s, allow_gaps=args.allow_gaps)


def _classify(args: argparse.Namespace) -> tuple[LogFile, str, pd.DataFrame, float]:
    # first: a bad log is refused before torch is imported (seconds); then it is read again,
    # a piece at a time, as it is classified
    log = _open(args)
    from aerofdc.logs.detect import classify_log, load_detector
    from aerofdc.logs.persistence import Rule

    model = args.model or _default_model()
    if model.lower().endswith(".onnx"):  # a graph of `aerofdc export`, run by ONNX Runtime
        from aerofdc.deploy.onnxfile import load_onnx_detector

        net, meta = load_onnx_detector(Path(model))
    else:
        net, meta = load_detector(model)
    if (args.k is None) != (args.n is None):
        raise InputError(
            "--k and --n: give both (a fault is declared when k of the last n windows name it)"
        )
    changes = {"k": args.k, "n": args.n, "threshold": args.threshold}
    changes = {key: value for key, value in changes.items() if value is not None}
    try:  # Rule checks its own values
        rule = dataclasses.replace(Rule.of(meta), **changes)
    except ValueError as err:
        flags = " ".join(f"--{key} {value}" for key, value in changes.items())
        raise InputError(f"{flags}: {err}") from None
    windows, rate = classify_log(log, net, meta, rule)
    return log, model, windows, rate


def _default_model() -> str:
    """The net evaluate registered in this project (reports/best_model.json, after make run),
    else the one the package ships (aerofdc.deploy.shipped)."""
    from aerofdc.deploy.shipped import shipped_model
    from aerofdc.logs.detect import default_model

    try:
        named = default_model()
        if Path(named).is_file():
            return named
    except InputError:
        named = None
    shipped = shipped_model()
    if shipped is not None:
        return str(shipped)
    raise InputError(
        f"{named or 'reports/best_model.json'}: missing, and this install ships no model; "
        "pass --model FILE or URI, or run the pipeline (make run)"
    )


def _check_output(path: Path) -> None:
    """InputError before any work when `path` cannot be written: a file where a folder must be."""
    for folder in path.parents:
        if folder.exists():
            if not folder.is_dir():
                raise InputError(f"{path}: cannot be written, {folder} is a file, not a folder")
            return


@contextlib.contextmanager
def _written(path: Path) -> Iterator[Path]:
    """atomic_file(path), a failed write (a full disk) an InputError naming `path`."""
    try:
        with atomic_file(path) as tmp:
            yield tmp
    except OSError as err:
        raise InputError(f"{path}: cannot be written: {err.strerror or err}") from None


def detect(args: argparse.Namespace) -> None:
    log_path = Path(args.log)
    out = Path(args.out) if args.out else log_path.with_name(f"{log_path.stem}.pred.csv")
    _check_output(out)
    log, model, windows, rate = _classify(args)
    from aerofdc.logs.detect import episodes

    with _written(out) as tmp:
        windows.to_csv(tmp, index=False, float_format="%.5g")
    found = episodes(windows)
    skipped = f", windows with the {len(log.gaps)} gap(s) skipped" if log.gaps else ""
    print(
        f"detect: {log.path}: {len(windows)} windows "
        f"({windows.t_end_s.iloc[0]:g}..{windows.t_end_s.iloc[-1]:g} s"
        f"{skipped}) with {model}: {rate:,.0f} windows/s; predictions in {out}"
    )
    if found.empty:
        print("detect: no fault episode found")
    else:
        print(
            f"detect: {len(found)} fault episode(s) (start/end: end times of the first/last "
            "window naming it):"
        )
        print(found.to_string(index=False))


def simulate_log(args: argparse.Namespace) -> None:
    from aerofdc.config import compose, validate
    from aerofdc.sim.simulate import FlightDiverged, check_flights, fly, inject_seeded

    overrides = [f"flights.{args.flight}.duration_min={args.minutes}"] if args.minutes else []
    cfg = validate(compose(args.profile, overrides))
    check_flights(cfg)
    if args.flight not in cfg.flights:
        raise InputError(f"--flight {args.flight}: unknown flight; known: {', '.join(cfg.flights)}")
    flight = cfg.flights[args.flight]
    try:
        result = fly(args.flight, flight, cfg.aircraft[flight.aircraft], cfg.simulate, args.seed)
    except FlightDiverged as err:
        raise InputError(f"--flight {args.flight} --seed {args.seed}: {err}") from None
    clean = result.table[[signals.TIME_COLUMN, *signals.COLUMNS]]
    faulty, plan = inject_seeded(clean, cfg.inject, args.seed, args.flight)
    out = Path(args.out)
    labels = Path(args.labels) if args.labels else out.with_name(f"{out.stem}.labels.csv")
    write_log(faulty, out)
    with atomic_file(labels) as tmp:
        faulty[[signals.TIME_COLUMN, "case", "fault_id"]].to_csv(
            tmp, index=False, float_format="%.9g"
        )
    print(
        f"simulate-log: {args.flight} ({flight.aircraft}, {len(faulty)} samples, "
        f"{faulty.time_s.iloc[-1]:.0f} s, "
        f"seed {args.seed}): {len(plan)} faults; log {out}, labels {labels}"
    )


def evaluate_log(args: argparse.Namespace) -> None:
    from aerofdc.logs.detect import log_measures, read_labels

    if args.out:
        _check_output(Path(args.out))
    faults = read_labels(Path(args.labels))
    log, model, windows, rate = _classify(args)
    summary, per_fault = log_measures(windows, faults, min_fault_s=args.min_fault_s)
    summary = {"log": str(log.path), "model": model, "windows_per_s": rate, **summary}
    if args.out:
        with _written(Path(args.out)) as tmp:
            tmp.write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"evaluate-log: {log.path} with {model} ({summary['windows']} windows, {rate:,.0f} "
        "windows/s)"
    )
    for key in (
        "window_accuracy",
        "macro_f1",
        "detection_rate",
        "median_delay_s",
        "p90_delay_s",
        "max_delay_s",
        "false_alarms_per_hour",
        "isolation_accuracy",
    ):
        print(f"  {key}: {summary[key]:.3f}")
    print(
        f"  faults detected: {summary['detected']} of {summary['faults']}; false alarms: "
        f"{summary['false_alarms']} in {summary['fault_free_hours']:.2f} fault-free hours"
    )
    with pd.option_context("display.width", 120):
        print(per_fault.to_string(index=False))


def _print_rates(record: dict[str, Any]) -> None:
    """The rule a model file had and the one chosen, with their rates (calibrate, adapt)."""
    for name in ("before", "after"):
        rates = record[name]
        print(
            f"  {name}: {rates['k']:.0f} of {rates['n']:.0f} windows, P(fault) >= "
            f"{rates['threshold']:.2f}: {rates['detection_rate']:.1%} of the faults detected, "
            f"median delay {rates['median_delay_s']:.1f} s (p90 {rates['p90_delay_s']:.1f}), "
            f"{rates['false_alarms_per_hour']:.2f} false alarms per fault-free hour"
        )


def _fault_free_logs(args: argparse.Namespace) -> tuple[Path, Config, list[LogFile]]:
    """calibrate's and adapt's output (checked), profile and fault-free logs (checked)."""
    from aerofdc.config import compose, validate

    out = Path(args.out)
    _check_output(out)
    cfg = validate(compose(args.profile))
    logs = [
        open_log(log, args.map, max_gap_s=args.max_gap_s, allow_gaps=args.allow_gaps)
        for log in args.log
    ]
    return out, cfg, logs


def calibrate(args: argparse.Namespace) -> None:
    out, cfg, logs = _fault_free_logs(args)
    from aerofdc.logs.calibrate import calibrate as choose_again

    result = choose_again(
        args.model,
        logs,
        out,
        inject=cfg.inject,
        min_fault_s=cfg.sdi.min_fault_s,
        max_false_alarms_per_hour=args.max_false_alarms_per_hour,
        seed=args.seed,
    )
    record = result.record
    print(
        f"calibrate: {len(logs)} fault-free log(s), {record['hours']:.2f} h, scored as they are "
        f"and with {record['faults_injected']} Table 3 faults injected (seed {args.seed})"
    )
    _print_rates(record)
    if not result.within_limit:
        print(
            f"calibrate: no rule keeps to {args.max_false_alarms_per_hour:g} false alarms per "
            "hour on these logs; the one with the fewest was taken"
        )
    print(f"calibrate: model file {out}")


def adapt(args: argparse.Namespace) -> None:
    out, cfg, logs = _fault_free_logs(args)
    from aerofdc.logs.adapt import adapt as fine_tune

    result = fine_tune(
        args.model,
        logs,
        out,
        cfg=cfg,
        epochs=args.epochs,
        copies=args.copies,
        holdout=args.holdout,
        max_false_alarms_per_hour=args.max_false_alarms_per_hour,
        seed=args.seed,
    )
    record = result.record
    acc, windows = record["held_out_accuracy"], record["windows"]
    print(
        f"adapt: {len(logs)} fault-free log(s), {record['hours']:.2f} h; trained on "
        f"{windows['train']} windows (as they are and {args.copies} times with Table 3 faults "
        f"injected, seed {args.seed}), {windows['held_out']} held out"
    )
    print(
        f"  held-out window accuracy {acc['before']:.1%} -> {acc['after']:.1%} "
        f"(epoch {record['epoch_kept']} of {args.epochs} kept; 0: the model's own weights)"
    )
    _print_rates(record)
    if not result.within_limit:
        print(
            f"adapt: no rule keeps to {args.max_false_alarms_per_hour:g} false alarms per "
            "hour on the held-out logs; the one with the fewest was taken"
        )
    print(f"adapt: model file {out}")


def export(args: argparse.Namespace) -> None:
    from aerofdc.deploy.onnxfile import CALIBRATION_WINDOWS
    from aerofdc.deploy.onnxfile import export as write_graphs
    from aerofdc.logs.detect import load_detector

    out = Path(args.out)
    _check_output(out / "model.onnx")
    net, meta = load_detector(args.model)
    done = write_graphs(net, meta, out, int8=args.int8, data=Path(args.data))
    print(f"export: {args.model} -> {done.fp32} ({done.fp32.stat().st_size / 1e6:.2f} MB)")
    if done.int8 is not None and done.agreement is not None:
        print(
            f"export: int8 -> {done.int8} ({done.int8.stat().st_size / 1e6:.2f} MB); it names "
            f"the class fp32 names on {done.agreement:.1%} of {CALIBRATION_WINDOWS} training "
            f"windows of {meta.splitter} fold {meta.fold}, those its ranges were calibrated on"
        )


def _reading_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--map", help="YAML map renaming columns and converting units into the log format"
    )
    p.add_argument(
        "--max-gap-s", type=float, default=MAX_GAP_S, help="longest allowed gap between samples [s]"
    )
    p.add_argument(
        "--allow-gaps",
        action="store_true",
        help="skip windows containing a longer gap instead of failing",
    )


def _fault_free_options(p: argparse.ArgumentParser, written: str, scored_on: str) -> None:
    """calibrate's and adapt's: the model, the fault-free logs, the output and the rule's
    limit, the faults' seed and the profile."""
    p.add_argument("model", help="model file or MLflow model URI")
    p.add_argument(
        "--log",
        action="append",
        required=True,
        help="a fault-free flight log of the aircraft (repeat for several)",
    )
    p.add_argument("--out", required=True, help=f"the {written} model file to write")
    _reading_options(p)
    p.add_argument(
        "--max-false-alarms-per-hour",
        type=float,
        default=1.0,
        help=f"the most false alarms per fault-free hour the rule may raise on {scored_on}",
    )
    p.add_argument("--seed", type=int, default=1, help="seed of the injected faults")
    p.add_argument("--profile", default="cpu", help="config profile: the faults' block, recipe")


def _log_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="flight log, .csv or .parquet (format: docs/flight-logs.md)")
    p.add_argument(
        "--model",
        help="model file or MLflow model URI (default: reports/best_model.json's pruned net)",
    )
    _reading_options(p)
    p.add_argument(
        "--k",
        type=int,
        help="persistence: declare a fault when K of the last N windows name it "
        "(default: the model file's rule)",
    )
    p.add_argument("--n", type=int, help="persistence: the N of --k")
    p.add_argument(
        "--threshold",
        type=float,
        help="a window names a fault only when its P(fault) = 1 - p0 is at least this "
        "(default: the model file's; 0 takes the net's answers as they are)",
    )


def ui(args: argparse.Namespace) -> None:
    """Serve the MLflow UI of the store a stage run from here logs to (tracking.uri of
    --params, MLFLOW_TRACKING_URI winning), with the link to aerofdc's runs."""
    from aerofdc import tracking

    uri = tracking.tracking_uri(tracking.configured_tracking(Path(args.params)).uri)
    link = f"http://{args.host}:{args.port}/#/experiments/1/runs{tracking.UI_QUERY}"
    print(f"aerofdc's runs in {uri}: {link}", flush=True)
    serve = ["mlflow", "ui", "--backend-store-uri", uri, "--host", args.host, "--port", args.port]
    os.execv(sys.executable, [sys.executable, "-m", *serve])


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, as every other bad input (not usage, then error)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    top = _Parser(prog="aerofdc", description=__doc__.splitlines()[0])
    sub = top.add_subparsers(dest="command", required=True)
    d = sub.add_parser("detect", help="classify every 30 s window of a flight log, one per second")
    _log_options(d)
    d.add_argument("--out", help="predictions CSV (default: LOG's name with .pred.csv)")
    d.set_defaults(func=detect)
    s = sub.add_parser(
        "simulate-log", help="fly a configured flight in JSBSim, inject faults, write a flight log"
    )
    s.add_argument("--flight", required=True, help="a flight of conf/flights, e.g. B1_cruise")
    s.add_argument("--out", required=True, help="log file to write (.csv or .parquet)")
    s.add_argument("--labels", help="per-sample labels CSV (default: LOG's name with .labels.csv)")
    s.add_argument(
        "--seed", type=int, default=1, help="turbulence, noise and fault seed (the pipeline's is 0)"
    )
    s.add_argument("--minutes", type=float, help="flight duration (default: the profile's)")
    s.add_argument("--profile", default="cpu", help="config profile for durations and faults")
    s.set_defaults(func=simulate_log)
    e = sub.add_parser("evaluate-log", help="detect on a log and score it against its true labels")
    _log_options(e)
    e.add_argument(
        "labels", help="per-sample labels CSV (time_s, case, fault_id), as simulate-log writes"
    )
    e.add_argument(
        "--min-fault-s",
        type=float,
        default=2.0,
        help="label rule: fault seconds that label a window",
    )
    e.add_argument("--out", help="write the measures as JSON")
    e.set_defaults(func=evaluate_log)
    c = sub.add_parser(
        "calibrate",
        help="choose a model's alarm rule again on fault-free logs of your aircraft (no training)",
    )
    _fault_free_options(c, "calibrated", "the logs")
    c.set_defaults(func=calibrate)
    a = sub.add_parser(
        "adapt",
        help="fine-tune a model on fault-free logs of your aircraft (Table 3's faults injected), "
        "then choose its alarm rule",
    )
    _fault_free_options(a, "adapted", "the logs' held-out part")
    a.add_argument("--epochs", type=int, default=8, help="fine-tuning epochs (the best is kept)")
    a.add_argument(
        "--copies", type=int, default=4, help="faulty copies of each log's training share"
    )
    a.add_argument(
        "--holdout",
        type=float,
        default=0.25,
        help="the share of each log's time held out to choose the epoch and the rule",
    )
    a.set_defaults(func=adapt)
    x = sub.add_parser("export", help="write a model as an ONNX graph (and an int8 copy)")
    x.add_argument("model", help="model file or MLflow model URI")
    x.add_argument("--out", required=True, help="folder for model.onnx (and model.int8.onnx)")
    x.add_argument("--int8", action="store_true", help="also a statically quantised int8 graph")
    x.add_argument(
        "--data",
        default="data",
        help="the pipeline's data folder: --int8 calibrates on its training windows of the "
        "model's fold",
    )
    x.set_defaults(func=export)
    u = sub.add_parser("ui", help="serve the MLflow UI of the pipeline's runs")
    u.add_argument("--port", default="5000")
    u.add_argument("--host", default="127.0.0.1")
    u.add_argument("--params", default="params.yaml", help="whose tracking.uri (params.yaml)")
    u.set_defaults(func=ui)
    return top


def _quiet_libraries() -> None:
    """Keep libraries' chatter (MLflow's database INFO lines; torch's, joblib's warnings) off
    stderr, where the command's one line answers a bad input; PYTHONWARNINGS shows warnings."""
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")  # read when mlflow is imported
    if not sys.warnoptions:
        warnings.simplefilter("ignore")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    _quiet_libraries()
    try:
        args.func(args)
    except (InputError, ConfigError, OSError) as err:  # OSError: a full disk, no permission
        first = str(err).splitlines()[0]  # Hydra's errors go on to list the search path
        print(f"aerofdc {args.command}: error: {first}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

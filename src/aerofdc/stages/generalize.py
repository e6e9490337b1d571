"""The generalize stage: is the accuracy real? (beyond the paper)

The paper shuffles overlapping windows into folds, so a test window shares up to 29 of its 30
seconds with training windows. This stage scores the same recipe where that cannot help:
- **splits**: `random` (the paper's protocol, fold 0), `grouped` (whole flight segments,
  fold 0) and leave-one-aircraft-out (train on the other aircraft, test on one);
- **models** on the same splits: the pipeline's VGG16-FDC (for `random`, the fine-tuned fold-0
  net itself), the prior art's shallow CNN on the raw SDI, and gradient boosting on per-row
  window statistics (aerofdc.nets.baselines);
- **fully covered drift windows** (a drift spanning the whole window looks clean after row
  normalisation) counted in and left out;
- **fresh flights**: every configured flight flown again with `generalize.fresh_seed`
  (turbulence, noise and faults all new), stacked as the stack stage does: the random-split
  models scored on them, and the registered best pruned net run as the flight-log detector
  (`aerofdc.logs.detect`) for detection rate, delay, false alarms and isolation;
- **an aircraft the net never saw**: each leave-one-aircraft-out net on its left-out aircraft's
  fresh flights under three decision rules (`_unseen_steps`), the last one chosen as
  `aerofdc calibrate` does on fault-free flight of that aircraft.

Writes the reports of artifacts.REPORTS (markdown, the four tables, DVC metrics) and
logs them to one MLflow run with the numbers. The splits live in aerofdc.data.folds, the model
kinds in aerofdc.nets.kinds, the flights flown again in aerofdc.sim.fresh, the detector's rows
in aerofdc.logs.flown and the report in aerofdc.report.generalization.
"""

from __future__ import annotations

import json
import logging

import mlflow
import numpy as np
import pandas as pd

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.datamodule import read_folds, read_store
from aerofdc.data.folds import generalization_splits, windows
from aerofdc.data.sdi import check_sdi, stack_flight
from aerofdc.io import write_table, write_text
from aerofdc.logs.calibrate import calibration_spans
from aerofdc.logs.detect import (
    choose_rule,
    default_model,
    load_detector,
    scored_spans,
    validation_spans,
)
from aerofdc.logs.flown import clean_rows, detector_rows, split_fault_free, unseen_rows
from aerofdc.logs.persistence import Rule, choose
from aerofdc.nets.evaluate import split_scores
from aerofdc.nets.kinds import KINDS, Vgg16, check_kinds, vgg16_epochs
from aerofdc.nets.train import check_training
from aerofdc.report.generalization import markdown, metrics
from aerofdc.sim.fresh import Flown, clean_flights, fresh_flights
from aerofdc.sim.simulate import check_flights

log = logging.getLogger(__name__)


def _stacked(cfg: Config, flights: list[Flown]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fresh flights' windows as the stack stage makes them: SDIs, labels, fully covered."""
    s = cfg.sdi
    stacked = [
        stack_flight(
            f.table,
            f.plan,
            aircraft=f.aircraft,
            flight=f.name,
            stride_s=s.stride_s,
            min_fault_s=s.min_fault_s,
            segment_s=s.segment_s,
        )
        for f in flights
    ]
    return (
        np.concatenate([sdi for sdi, _, _ in stacked]),
        np.concatenate([labels for _, labels, _ in stacked]),
        np.concatenate([meta.fully_covered.to_numpy(dtype=bool) for _, _, meta in stacked]),
    )


def _header(cfg: Config, method: str, fresh_windows: int) -> str:
    g = cfg.generalize
    return (
        f"Profile {cfg.profile}; augmentation {method}; VGG16-FDC as the finetune stage trains "
        f"it ({cfg.train.epochs} epochs, width {cfg.model.width}, {cfg.model.weights} init; "
        f"{vgg16_epochs(cfg)} epochs for the splits other than random), the shallow CNN "
        f"{g.shallow_epochs} epochs (Adam {g.shallow_lr:g}), gradient boosting on per-row "
        f"statistics. Fresh flights: seed {g.fresh_seed} for turbulence, noise and faults "
        f"({fresh_windows} windows at stride {cfg.sdi.stride_s:g} s)."
    )


def _unseen_steps(
    cfg: Config,
    art: Artifacts,
    fold: int,
    aircraft: str,
    vgg16: Vgg16,
    flights: list[Flown],
    fault_free: list[Flown],
) -> pd.DataFrame:
    """The leave-one-aircraft-out net of `aircraft` on that aircraft's fresh flights under
    three decision rules: its plain answers; the rule chosen on its own validation windows (of
    the other aircraft), as prune chooses one; and the rule chosen again (`aerofdc calibrate`)
    on the first `generalize.calibrate_minutes` of the aircraft's fault-free flights, its false
    alarms counted on the rest of them."""
    g, min_fault_s = cfg.generalize, cfg.sdi.min_fault_s
    net, meta = vgg16.net, vgg16.meta
    validation = validation_spans(art, "loao", fold, folds=art.generalize_splits)
    own, _ = choose_rule(net, meta, validation, min_fault_s)
    first, rest = split_fault_free(
        [f for f in fault_free if f.aircraft == aircraft], g.calibrate_minutes
    )
    spans = calibration_spans(first, cfg.inject, g.clean_seed)
    calibrated, _ = choose(scored_spans(net, meta, spans, min_fault_s))
    rules = {"plain answers": Rule(), "rule from its validation": own, "calibrated": calibrated}
    fresh = [f for f in flights if f.aircraft == aircraft]
    table = unseen_rows(net, meta, rules, fresh, rest, min_fault_s)
    hours = sum(float(log.time_s[-1] - log.time_s[0]) for log in first) / 3600
    table.insert(0, "aircraft", aircraft)
    return table.assign(calibrated_on_hours=hours)


def run(cfg: Config) -> None:
    check_flights(cfg)
    check_sdi(cfg)
    check_training(cfg)
    check_kinds(cfg)
    art = Artifacts.of(cfg)
    method = art.require_picked_method()
    sdi, labels = read_store(art.sdi)
    meta = pd.read_parquet(art.sdi / "meta.parquet")
    folds = read_folds(art.folds, len(labels))
    table, splits = generalization_splits(folds, meta, cfg.cv.val_fraction, cfg.cv.seed)
    art.generalize.mkdir(parents=True, exist_ok=True)
    write_table(table, art.generalize_splits)
    table = read_folds(art.generalize_splits, len(labels))
    covered = meta.fully_covered.to_numpy(dtype=bool)
    kinds = {
        name: KINDS[name](cfg, art.generalize_splits, method) for name in cfg.generalize.models
    }
    rows, fresh_rows, unseen, steps = [], [], [], []
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    params = {
        "profile": cfg.profile,
        "method": method,
        "models": ",".join(cfg.generalize.models),
        "fresh_seed": cfg.generalize.fresh_seed,
    }
    with tracking.stage_run("generalize", params):
        best = default_model(art)
        flights = fresh_flights(cfg)  # flown once up front: every split's detector rows read them
        fault_free = clean_flights(cfg)
        fresh_sdi, fresh_labels, fresh_covered = _stacked(cfg, flights)
        for split in splits:
            test = windows(table, split.splitter, split.fold, "test")
            for name, kind in kinds.items():
                kind.fit(split.splitter, split.fold)
                predicted = kind.predict(np.asarray(sdi[test]))
                row = split_scores(labels[test], predicted, covered[test])
                where = {"split": split.name, "test_aircraft": split.test_aircraft}
                rows.append({**where, "model": name, **row})
                log.info(
                    "%s (test %s) %s: accuracy %.3f, macro-F1 %.3f (majority %.3f)",
                    *(split.name, split.test_aircraft, name),
                    *(row["accuracy"], row["macro_f1"], row["majority_rate"]),
                )
            vgg16 = kinds.get("vgg16")
            if split.splitter == "loao" and isinstance(vgg16, Vgg16):
                # the detector on fresh flights of an aircraft its net never saw
                mine = [f for f in flights if f.aircraft == split.test_aircraft]
                model = f"vgg16 trained without {split.test_aircraft}"
                unseen.append(
                    detector_rows(vgg16.net, vgg16.meta, model, mine, cfg.sdi.min_fault_s)
                )
                steps.append(
                    _unseen_steps(
                        cfg, art, split.fold, split.test_aircraft, vgg16, flights, fault_free
                    )
                )
            if split.splitter == "random":  # the fresh flights: scored by the random split's
                for name, kind in kinds.items():
                    scored = split_scores(fresh_labels, kind.predict(fresh_sdi), fresh_covered)
                    fresh_rows.append({"model": name, **scored})
        best_net, best_meta = load_detector(best)
        detector = pd.concat(
            [detector_rows(best_net, best_meta, best, flights, cfg.sdi.min_fault_s), *unseen],
            ignore_index=True,
        )
        clean = clean_rows(best_net, best_meta, fault_free)
        split_table, fresh_table = pd.DataFrame(rows), pd.DataFrame(fresh_rows)
        steps_table = pd.concat(steps, ignore_index=True) if steps else pd.DataFrame()
        fresh_table = fresh_table.assign(split="fresh flights")
        tables = {
            "splits": split_table,
            "fresh": fresh_table,
            "detector": detector,
            "unseen": steps_table,
        }
        for part, df in (tables | {"clean": clean}).items():
            df.to_csv(art.report("generalize", part), index=False, float_format="%.4f")
        header = _header(cfg, method, len(fresh_sdi))
        text = markdown(split_table, fresh_table, detector, clean, steps_table, header)
        write_text(art.report("generalize", "markdown"), text)
        numbers = metrics(split_table, fresh_table, detector, clean, steps_table)
        text_json = json.dumps(numbers, indent=2, allow_nan=False) + "\n"
        write_text(art.report("generalize", "metrics"), text_json)
        mlflow.log_metrics(tracking.metric_values(numbers))
        for path in art.reports_of("generalize"):
            mlflow.log_artifact(str(path))
    log.info("\n%s", text)

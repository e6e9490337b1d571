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
  (`aerofdc.logs.detect`) for detection rate, delay, false alarms and isolation.

Writes reports/generalization.md and .csv, reports/generalization_fresh.csv and
reports/generalization_metrics.json (DVC metrics); one MLflow parent run with the numbers.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import lightning as L
import mlflow
import numpy as np
import pandas as pd
import torch
from torch import nn

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data import signals
from aerofdc.data.datamodule import SdiDataModule, read_folds, read_store
from aerofdc.data.faults import N_CLASSES, majority_rate
from aerofdc.data.folds import segment_key, windows
from aerofdc.data.sdi import check_sdi, stack_flight
from aerofdc.errors import InputError
from aerofdc.io import write_table, write_text
from aerofdc.logs.detect import classify_log, default_model, load_detector, log_measures
from aerofdc.logs.flightlog import FlightLog
from aerofdc.nets.baselines import ShallowSdiCnn, boosting, row_features
from aerofdc.nets.evaluate import predict, scores
from aerofdc.nets.model import build_vgg16_fdc, init_weights
from aerofdc.nets.modelfile import ModelMeta, load_model_file
from aerofdc.nets.train import check_training, fdc_module, fit
from aerofdc.sim.simulate import FlightDiverged, check_flights, fly_all, inject_seeded

LOAO = "leave-one-aircraft-out"


def split_table(
    folds: pd.DataFrame, meta: pd.DataFrame, val_fraction: float, seed: int
) -> pd.DataFrame:
    """The splits in the folds table's format: fold 0 of `random` and `grouped`, and splitter
    `loao` with one fold per aircraft (test: that aircraft; validation: a random share of the
    other aircraft's whole segments; train: the rest)."""
    parts = [folds[(folds.splitter.isin(["random", "grouped"])) & (folds.fold == 0)]]
    rng = np.random.default_rng(seed)
    segment = segment_key(meta)
    for k, aircraft in enumerate(sorted(meta.aircraft.unique())):
        role = np.where(meta.aircraft == aircraft, "test", "train").astype(object)
        others = segment[role == "train"].unique()
        val = rng.choice(others, max(1, round(val_fraction * len(others))), replace=False)
        role[(role == "train") & segment.isin(val).to_numpy()] = "val"
        parts.append(
            pd.DataFrame(
                {"splitter": "loao", "fold": k, "window": np.arange(len(meta)), "role": role}
            )
        )
    return pd.concat(parts, ignore_index=True)


def _fit(
    cfg: Config, net: nn.Module, datamodule: SdiDataModule, epochs: int, **changes: Any
) -> nn.Module:
    """Train `net` with the train recipe (`changes` override single settings)."""
    t = cfg.train
    L.seed_everything(t.seed, verbose=False)
    module = fdc_module(net, t, **changes)
    return fit(module, datamodule, t, epochs).net.eval()


@torch.inference_mode()
def _predict_raw(net: nn.Module, sdi: np.ndarray, mean: float, std: float) -> np.ndarray:
    x = (torch.from_numpy(np.ascontiguousarray(sdi, dtype=np.float32)) - mean) / std
    return torch.cat([net(x[i : i + 1000, None]) for i in range(0, len(x), 1000)]).argmax(1).numpy()


def vgg16_epochs(cfg: Config) -> int:
    """The epochs of the VGG16 nets this stage trains itself."""
    g = cfg.generalize
    return cfg.train.epochs if g.vgg16_epochs is None else g.vgg16_epochs


class Models:
    """Trains each model on one split and answers `predict(name, sdi) -> classes`."""

    def __init__(self, cfg: Config, table_file: Path, method: str):
        self.cfg, self.table_file, self.method = cfg, table_file, method
        art = Artifacts.of(cfg)
        self.store, self.index_file = art.sdi, art.index_map(method)
        self.sdi, self.labels = read_store(self.store)
        self.trained: dict[str, Any] = {}

    def _datamodule(self, splitter: str, fold: int, index_file: Path | None) -> SdiDataModule:
        t, m = self.cfg.train, self.cfg.model
        return SdiDataModule(
            self.store,
            self.table_file,
            index_file,
            image_size=self.cfg.augment.image_size,
            splitter=splitter,
            fold=fold,
            batch_size=t.batch_size,
            eval_batch_size=t.eval_batch_size,
            mean=m.mean,
            std=m.std,
            seed=t.seed,
            score_test=False,
        )

    def train(self, name: str, splitter: str, fold: int) -> None:
        cfg, t, g = self.cfg, self.cfg.train, self.cfg.generalize
        if name == "vgg16" and splitter == "random":
            # the paper's protocol: the fine-tuned fold-0 net of the pipeline itself, if it was
            # trained on random folds (models/finetune/<method>/fold0 holds whichever cv.splitter
            # ran)
            path = Artifacts.of(cfg).require_parent(self.method, 0)
            net, meta = load_model_file(path)
            if meta.splitter != "random":
                raise InputError(
                    f"{path}: trained on {meta.splitter!r} folds; the random row needs the "
                    "net of cv.splitter=random (rerun finetune)"
                )
            self.trained[name] = net, meta
        elif name == "vgg16":
            net = build_vgg16_fdc(N_CLASSES, cfg.model.width, cfg.model.arch, cfg.model.dropout)
            init_weights(net, cfg.model.weights)
            dm = self._datamodule(splitter, fold, self.index_file)
            meta = ModelMeta(self.method, cfg.augment.image_size, cfg.model.mean, cfg.model.std)
            self.trained[name] = (_fit(cfg, net, dm, vgg16_epochs(cfg)), meta)
        elif name == "shallow_cnn":
            dm = self._datamodule(splitter, fold, None)
            # the prior art's own recipe: Adam at a constant lr, no schedule or smoothing
            self.trained[name] = _fit(
                cfg,
                ShallowSdiCnn(),
                dm,
                g.shallow_epochs,
                optimizer="adam",
                lr=g.shallow_lr,
                weight_decay=0.0,
                scheduler="none",
                label_smoothing=0.0,
            )
        elif name == "boosting":
            table = read_folds(self.table_file, len(self.labels))
            train = np.concatenate([windows(table, splitter, fold, r) for r in ("train", "val")])
            self.trained[name] = boosting(t.seed).fit(
                row_features(np.asarray(self.sdi[train])), self.labels[train]
            )
        else:
            raise InputError(f"generalize.models: unknown model {name!r}")

    def predict(self, name: str, sdi: np.ndarray) -> np.ndarray:
        model = self.trained[name]
        if name == "vgg16":
            net, meta = model
            with torch.inference_mode():
                return predict(net, meta, sdi).argmax(1)
        if name == "shallow_cnn":
            return _predict_raw(model, sdi, self.cfg.model.mean, self.cfg.model.std)
        return model.predict(row_features(sdi))


def _score_row(labels: np.ndarray, predicted: np.ndarray, covered: np.ndarray) -> dict[str, Any]:
    s, kept = scores(labels, predicted), ~covered
    return {
        "test_windows": len(labels),
        "accuracy": s["accuracy"],
        "macro_f1": s["macro_f1"],
        "accuracy_without_fully_covered": float((labels[kept] == predicted[kept]).mean()),
        "fully_covered_windows": int(covered.sum()),
        "majority_rate": majority_rate(labels),
    }


def _fly_again(cfg: Config, seed: int, what: str) -> list[tuple[str, str, pd.DataFrame]]:
    """Every configured flight flown again with simulation seed `seed` for
    `generalize.flight_scale` of its duration: (flight, aircraft, clean table) sorted by flight;
    a flight that diverges is reported and left out."""
    scale = cfg.generalize.flight_scale
    flights = {
        name: dataclasses.replace(f, duration_min=f.duration_min * scale)
        for name, f in cfg.flights.items()
    }
    again = dataclasses.replace(
        cfg, simulate=dataclasses.replace(cfg.simulate, seed=seed), flights=flights
    )
    out = []
    for result in fly_all(again):
        if isinstance(result, FlightDiverged):
            print(f"generalize: {what} flight left out: {result}")
            continue
        clean = result.table[[signals.TIME_COLUMN, *signals.COLUMNS]]
        out.append((result.name, cfg.flights[result.name].aircraft, clean))
    return sorted(out, key=lambda item: item[0])


def fresh_flights(cfg: Config) -> list[tuple[str, str, pd.DataFrame, pd.DataFrame]]:
    """Every configured flight flown and injected again with `generalize.fresh_seed`:
    (flight, aircraft, faulty table, fault plan)."""
    seed = cfg.generalize.fresh_seed
    out = []
    for name, aircraft, clean in _fly_again(cfg, seed, "fresh"):
        faulty, plan = inject_seeded(clean, cfg.inject, seed, name)
        out.append((name, aircraft, faulty, plan))
    return out


def clean_flights(cfg: Config) -> list[tuple[str, str, pd.DataFrame]]:
    """Every configured flight flown once more with `generalize.clean_seed` and no fault, for
    false alarms per hour of truly fault-free flight."""
    return _fly_again(cfg, cfg.generalize.clean_seed, "fault-free")


def _as_log(name: str, table: pd.DataFrame) -> FlightLog:
    return FlightLog(
        Path(name),
        table[signals.TIME_COLUMN].to_numpy(),
        table[list(signals.COLUMNS)].to_numpy(),
        [],
    )


def clean_rows(
    net: nn.Module, meta: ModelMeta, flights: list[tuple[str, str, pd.DataFrame]]
) -> pd.DataFrame:
    """False alarms of the detector (its persistence rule included) on fault-free flights."""
    rows = []
    no_faults = pd.DataFrame(columns=["fault_id", "case", "start_s", "end_s"])
    for name, aircraft, table in flights:
        windows_table, _ = classify_log(_as_log(name, table), net, meta)
        summary, _ = log_measures(windows_table, no_faults)
        rows.append(
            {
                "flight": name,
                "aircraft": aircraft,
                "hours": summary["fault_free_hours"],
                "false_alarms": summary["false_alarms"],
                "false_alarms_per_hour": summary["false_alarms_per_hour"],
                "window_false_alarm_rate": float((windows_table.case != 0).mean()),
            }
        )
    return pd.DataFrame(rows)


def markdown(
    split_rows: pd.DataFrame,
    fresh_rows: pd.DataFrame,
    detector: pd.DataFrame,
    clean: pd.DataFrame,
    header: str,
) -> str:
    lines = [
        header,
        "",
        "## Splits (test part of each; accuracy in %)",
        "",
        (
            "| split | test aircraft | model | test windows | accuracy | macro-F1 | accuracy "
            "without fully covered "
            "drifts | majority rate |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in split_rows.itertuples():
        lines.append(
            f"| {r.split} | {r.test_aircraft} | {r.model} | {r.test_windows} | "
            f"{100 * r.accuracy:.2f} | "
            f"{r.macro_f1:.3f} | {100 * r.accuracy_without_fully_covered:.2f} | "
            f"{100 * r.majority_rate:.2f} |"
        )
    lines += [
        "",
        "## Fresh flights (new seeds of every flight; models of the random split)",
        "",
        (
            "| model | windows | accuracy | macro-F1 | accuracy without fully covered drifts | "
            "majority rate |"
        ),
        "|---|---|---|---|---|---|",
    ]
    for r in fresh_rows.itertuples():
        lines.append(
            f"| {r.model} | {r.test_windows} | {100 * r.accuracy:.2f} | {r.macro_f1:.3f} | "
            f"{100 * r.accuracy_without_fully_covered:.2f} | {100 * r.majority_rate:.2f} |"
        )
    lines += [
        "",
        "## The flight-log detector on the fresh flights (a window every second)",
        "",
        (
            "The best pruned net on every fresh flight, then each leave-one-aircraft-out "
            "VGG16-FDC on the fresh "
            "flights of the aircraft it never saw."
        ),
        "",
        (
            "| flight | aircraft | model | windows | window accuracy | macro-F1 | faults "
            "detected | median delay [s] | "
            "false alarms per fault-free hour | isolation accuracy | windows/s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in detector.itertuples():
        lines.append(
            f"| {r.flight} | {r.aircraft} | {r.model} | {r.windows} | "
            f"{100 * r.window_accuracy:.2f} | {r.macro_f1:.3f} | "
            f"{r.detected}/{r.faults} | {r.median_delay_s:.1f} | {r.false_alarms_per_hour:.1f} | "
            f"{r.isolation_accuracy:.3f} | {r.windows_per_s:,.0f} |"
        )
    lines += [
        "",
        "## The detector on fault-free flights (every flight flown again, no fault injected)",
        "",
        (
            "| flight | aircraft | hours | false alarms | false alarms per hour | windows naming a "
            "fault |"
        ),
        "|---|---|---|---|---|---|",
    ]
    for r in clean.itertuples():
        lines.append(
            f"| {r.flight} | {r.aircraft} | {r.hours:.2f} | {r.false_alarms} | "
            f"{r.false_alarms_per_hour:.2f} | "
            f"{100 * r.window_false_alarm_rate:.2f} % |"
        )
    return "\n".join(lines) + "\n"


def run(cfg: Config) -> None:
    check_flights(cfg)
    check_sdi(cfg)
    check_training(cfg)
    art = Artifacts.of(cfg)
    reports = art.reports
    method = art.require_picked_method()
    sdi, labels = read_store(art.sdi)
    meta = pd.read_parquet(art.sdi / "meta.parquet")
    folds = read_folds(art.folds, len(labels))
    out = art.generalize
    out.mkdir(parents=True, exist_ok=True)
    table_file = out / "splits.parquet"
    write_table(split_table(folds, meta, cfg.cv.val_fraction, cfg.cv.seed), table_file)
    table = read_folds(table_file, len(labels))
    aircraft = sorted(meta.aircraft.unique())
    splits = [("random", "random", 0, "all"), ("grouped", "grouped", 0, "all")]
    splits += [(LOAO, "loao", k, a) for k, a in enumerate(aircraft)]
    covered = meta.fully_covered.to_numpy(dtype=bool)
    models = Models(cfg, table_file, method)
    rows = []
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    with tracking.stage_run(
        "generalize",
        {
            "profile": cfg.profile,
            "method": method,
            "models": ",".join(cfg.generalize.models),
            "fresh_seed": cfg.generalize.fresh_seed,
        },
    ):
        best = default_model(art)
        # fresh flights, flown once up front: every split's detector rows read them
        flights = fresh_flights(cfg)
        fresh = [
            stack_flight(
                f,
                plan,
                aircraft=a,
                flight=n,
                stride_s=cfg.sdi.stride_s,
                min_fault_s=cfg.sdi.min_fault_s,
                segment_s=cfg.sdi.segment_s,
            )
            for n, a, f, plan in flights
        ]
        fresh_sdi = np.concatenate([f[0] for f in fresh])
        fresh_y = np.concatenate([f[1] for f in fresh])
        fresh_covered = np.concatenate([f[2].fully_covered.to_numpy(dtype=bool) for f in fresh])
        fresh_rows, unseen = [], []
        for split, splitter, fold, test_aircraft in splits:
            test = windows(table, splitter, fold, "test")
            for name in cfg.generalize.models:
                models.train(name, splitter, fold)
                row = {
                    "split": split,
                    "test_aircraft": test_aircraft,
                    "model": name,
                    **_score_row(
                        labels[test], models.predict(name, np.asarray(sdi[test])), covered[test]
                    ),
                }
                rows.append(row)
                print(
                    f"generalize: {split} (test {test_aircraft}) {name}: accuracy "
                    f"{row['accuracy']:.3f}, "
                    f"macro-F1 {row['macro_f1']:.3f} (majority {row['majority_rate']:.3f})"
                )
            if splitter == "loao" and "vgg16" in cfg.generalize.models:
                # the detector on fresh flights of an aircraft its net never saw
                net, net_meta = models.trained["vgg16"]
                mine = [f for f in flights if f[1] == test_aircraft]
                unseen.append(
                    detector_rows(
                        net,
                        net_meta,
                        f"vgg16 trained without {test_aircraft}",
                        mine,
                        cfg.sdi.min_fault_s,
                    )
                )
            if split == "random":  # the fresh flights are scored by the nets of the random split
                for name in cfg.generalize.models:
                    fresh_rows.append(
                        {
                            "model": name,
                            **_score_row(fresh_y, models.predict(name, fresh_sdi), fresh_covered),
                        }
                    )
        split_rows, fresh_table = pd.DataFrame(rows), pd.DataFrame(fresh_rows)
        best_net, best_meta = load_detector(best)
        detector = pd.concat(
            [detector_rows(best_net, best_meta, best, flights, cfg.sdi.min_fault_s), *unseen],
            ignore_index=True,
        )
        clean = clean_rows(best_net, best_meta, clean_flights(cfg))
        header = (
            f"Profile {cfg.profile}; augmentation {method}; VGG16-FDC as the finetune stage "
            "trains it "
            f"({cfg.train.epochs} epochs, width {cfg.model.width}, {cfg.model.weights} init; "
            f"{vgg16_epochs(cfg)} epochs for the splits other than random), "
            "the shallow CNN "
            f"{cfg.generalize.shallow_epochs} epochs (Adam {cfg.generalize.shallow_lr:g}), "
            "gradient boosting on "
            f"per-row statistics. Fresh flights: seed {cfg.generalize.fresh_seed} for "
            "turbulence, noise and "
            f"faults ({len(fresh_sdi)} windows at stride {cfg.sdi.stride_s:g} s)."
        )
        split_rows.to_csv(reports / "generalization.csv", index=False, float_format="%.4f")
        fresh_table.assign(split="fresh flights").to_csv(
            reports / "generalization_fresh.csv", index=False, float_format="%.4f"
        )
        detector.to_csv(reports / "generalization_detector.csv", index=False, float_format="%.4f")
        clean.to_csv(reports / "generalization_clean.csv", index=False, float_format="%.4f")
        write_text(
            reports / "generalization.md",
            markdown(split_rows, fresh_table, detector, clean, header),
        )
        metrics = _metrics(split_rows, fresh_table, detector)
        metrics["fault_free"] = {
            "hours": float(clean.hours.sum()),
            "false_alarms": int(clean.false_alarms.sum()),
            "false_alarms_per_hour": float(clean.false_alarms.sum() / clean.hours.sum()),
        }
        write_text(
            reports / "generalization_metrics.json",
            json.dumps(metrics, indent=2, allow_nan=False) + "\n",
        )
        mlflow.log_metrics(tracking.metric_values(metrics))
        for name in (
            "generalization.md",
            "generalization.csv",
            "generalization_fresh.csv",
            "generalization_detector.csv",
            "generalization_clean.csv",
            "generalization_metrics.json",
        ):
            mlflow.log_artifact(str(reports / name))
    print((reports / "generalization.md").read_text())


def detector_rows(
    net: nn.Module,
    meta: ModelMeta,
    model: str,
    flights: list[tuple[str, str, pd.DataFrame, pd.DataFrame]],
    min_fault_s: float,
) -> pd.DataFrame:
    """The flight-log detector's measures on each fresh flight: `net` run a window every second."""
    rows = []
    for name, aircraft, faulty, plan in flights:
        windows_table, rate = classify_log(_as_log(name, faulty), net, meta)
        summary, _ = log_measures(windows_table, plan, min_fault_s=min_fault_s)
        f1 = {f"f1 {c}": v for c, v in summary.pop("per_class_f1").items()}
        rows.append(
            {
                "flight": name,
                "aircraft": aircraft,
                "model": model,
                **summary,
                "windows_per_s": rate,
                **f1,
            }
        )
    return pd.DataFrame(rows)


def _metrics(
    split_rows: pd.DataFrame, fresh: pd.DataFrame, detector: pd.DataFrame
) -> dict[str, Any]:
    def clean(v: float) -> float | None:
        return float(v) if np.isfinite(v) else None

    out: dict[str, Any] = {}
    for (split, model), part in split_rows.groupby(["split", "model"], sort=False):
        out[f"{split}/{model}"] = {
            "accuracy": clean(part.accuracy.mean()),
            "macro_f1": clean(part.macro_f1.mean()),
        }
    for r in fresh.itertuples():
        out[f"fresh/{r.model}"] = {"accuracy": clean(r.accuracy), "macro_f1": clean(r.macro_f1)}
    detector = detector[detector.model == detector.model.iloc[0]]  # the best pruned net's rows
    out["detector"] = {
        "detection_rate": clean(detector.detected.sum() / max(detector.faults.sum(), 1)),
        "median_delay_s": clean(detector.median_delay_s.median()),
        "false_alarms_per_hour": clean(
            detector.false_alarms.sum() / detector.fault_free_hours.sum()
        )
        if detector.fault_free_hours.sum()
        else None,
        "windows_per_s": clean(detector.windows_per_s.median()),
    }
    return out

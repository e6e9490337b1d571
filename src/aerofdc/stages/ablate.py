"""`make ablate`: which data and training settings make VGG16-FDC learn, one factor at a time.

Every setting trains fold 0 of each splitter in `ablate.splitters` (random: the paper's
shuffled windows; grouped: whole flight segments, where overlapping windows cannot leak) and
is scored on that fold's validation part only: the test parts stay held out for the pipeline.

- Data factors (flight minutes, SDI stride) rerun the data stages: `prepare` calls the stage
  scripts into `data/ablate/<name>/`, one folder per data setting (flights flown once per
  flight set, the stride stages per setting).
- Image sizes (`IMAGE_SIZES`) need index maps of their own: `prepare_sizes` runs the augment
  stage into `data/ablate/<base>_<size>px/`, which shares the base's SDIs and folds.
- Training factors are Hydra multiruns of `pipelines/ablate.py` over one key each, from the
  profile's own values (the base): `python pipelines/ablate.py -m model.arch=vgg16,vgg16_bn`.

Each setting is one nested MLflow run under the parent `ablation` run that `make ablate`
opens (`tracking.parent_run`; a training factor's multirun is a sweep run between them), and
one row file under `ablate.rows` (data/ablate/rows), named by a digest of what shapes
training: a rerun skips the settings already done. `report` gathers the rows
into `reports/ablation.csv` and `.md`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import lightning as L
import mlflow
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.config import Config, load_params, tracked
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.folds import check_ablate_splitters
from aerofdc.io import write_text
from aerofdc.nets.model import build_vgg16_fdc, count_parameters, init_weights
from aerofdc.nets.train import FdcModule, check_training, fit

ROOT = Path(__file__).resolve().parents[2]
ABLATE_DIR = Path("data") / "ablate"
BASE = "base"

TABLE1_MIN = {"Y_lto": 295, "B1_cruise": 151, "B1_free": 327, "B2_lto": 67, "D_cruise": 162}
# Flight sets, as overrides of the profile; each pins its durations (the profile's own may
# change: the cpu profile now flies 4x Table 1).
FLIGHT_SETS = {
    "table1": [f"flights.{f}.duration_min={m}" for f, m in TABLE1_MIN.items()],
    "table1x2": [f"flights.{f}.duration_min={2 * m}" for f, m in TABLE1_MIN.items()],
    "table1x4": [f"flights.{f}.duration_min={4 * m}" for f, m in TABLE1_MIN.items()],
    "48min": [f"flights.{f}.duration_min=48" for f in TABLE1_MIN],
}
# Data settings: name -> (flight set, overrides of the stride stages). The first is the base.
DATA_SETTINGS = {
    "table1_stride2": ("table1", ["sdi.stride_s=2.0"]),
    "table1_stride4": ("table1", ["sdi.stride_s=4.0"]),
    "table1_stride1": ("table1", ["sdi.stride_s=1.0"]),
    "table1x2_stride2": ("table1x2", ["sdi.stride_s=2.0"]),  # twice the paper's flight minutes
    # as many windows as the base, from two and four times the flight minutes (fault episodes)
    "table1x2_stride4": ("table1x2", ["sdi.stride_s=4.0"]),
    "table1x4_stride8": ("table1x4", ["sdi.stride_s=8.0"]),
    "table1x4_stride2": ("table1x4", ["sdi.stride_s=2.0"]),  # the cpu flights at the base's stride
    "48min_stride4": ("48min", ["sdi.stride_s=4.0"]),  # the old cpu profile's data
}
# The base's method, whatever the profile trains: All_Tile, the paper's Table 4 favourite.
BASE_METHOD = "all_tile"
# Training factors, one Hydra multirun each on the base data: key -> the values other than
# the base's (a value equal to the base's would only find the base's row).
TRAINING_FACTORS: dict[str, list[str | float]] = {
    "augment": ["all_repeat"],  # a Hydra group: conf/augment/<name>.yaml (All_Flip: Table 4)
    "model.arch": ["vgg16"],
    "model.dropout": [0.5],
    "train.scheduler": ["none"],
    "model.width": [0.0625, 0.25],
    "train.epochs": [6, 24],
}
METHODS = [BASE_METHOD, *map(str, TRAINING_FACTORS["augment"])]  # the maps every data setting needs
# Image sizes other than the base's: each needs its own index maps, so each trains on a folder
# `<data>_<size>px` that shares that data setting's SDIs and folds (symlinks) and holds its maps.
IMAGE_SIZES = [64]


def setting(cfg: Config) -> dict[str, Any]:
    """What shapes a setting's training (its row digest and MLflow params)."""
    # the folder the SDIs come from (an image-size folder shares the base's)
    return {
        "data": (Path(cfg.paths.data) / "sdi").resolve().parent.name,
        "method": cfg.augment.methods[0],
        "image_size": cfg.augment.image_size,
        "model": tracked(cfg.model),
        "train": tracked(cfg.train),
        "splitters": list(cfg.ablate.splitters),
    }


def _digest(values: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:16]


class _Progress(L.Callback):
    def __init__(self, label: str):
        self.label = label

    def on_validation_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        assert isinstance(module, FdcModule)  # train_fold0 fits an FdcModule: reads history
        if module.history and not trainer.sanity_checking:
            row = module.history[-1]
            print(
                f"ablate: {self.label} epoch {row['epoch']}: train acc {row['train_acc']:.3f}, "
                f"val acc {row['val_acc']:.3f}",
                flush=True,
            )


def train_fold0(cfg: Config, splitter: str) -> dict[str, float]:
    """Train fold 0 of `splitter`; the last epoch's train and validation accuracy, and seconds."""
    cfg.cv.splitter = splitter
    method, t = cfg.augment.methods[0], cfg.train
    datamodule = datamodule_for(cfg, method, 0, score_test=False)
    L.seed_everything(t.seed, verbose=False)
    net = build_vgg16_fdc(width=cfg.model.width, arch=cfg.model.arch, dropout=cfg.model.dropout)
    init_weights(net, cfg.model.weights)
    module = FdcModule(net, t)
    started = time.perf_counter()
    fit(module, datamodule, t, callbacks=[_Progress(splitter)], progress=False)
    seconds = time.perf_counter() - started
    last = module.history[-1]
    for row in module.history:
        mlflow.log_metrics(
            {f"{splitter}_{k}": v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
        )
    return {
        f"{splitter}_val_acc": last["val_acc"],
        f"{splitter}_val_f1": last["val_f1"],
        f"{splitter}_train_acc": last["train_acc"],
        f"{splitter}_seconds": seconds,
        f"{splitter}_train_windows": len(datamodule.windows["train"]),
        "parameters": count_parameters(net),
    }


def run(cfg: Config) -> dict[str, Any]:
    """One setting (every splitter), unless its row exists; returns the row."""
    check_training(cfg)
    check_ablate_splitters(cfg)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    values = setting(cfg)
    row_file = Path(cfg.ablate.rows) / f"{_digest(values)}.json"
    if row_file.is_file():
        print(f"ablate: {values['data']}: this setting is done ({row_file})")
        return json.loads(row_file.read_text())
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    row: dict[str, Any] = {"data": values["data"], "setting": json.dumps(values, sort_keys=True)}
    with tracking.stage_run(
        f"ablate data={values['data']}",
        values,
        {"data": values["data"]},
        parent_run_id=cfg.tracking.parent_run,
    ):
        for splitter in cfg.ablate.splitters:
            row.update(train_fold0(cfg, splitter))
            print(
                f"ablate: {values['data']}: {splitter} val acc {row[f'{splitter}_val_acc']:.3f} "
                f"(train {row[f'{splitter}_train_acc']:.3f}, {row[f'{splitter}_seconds']:.0f} s)",
                flush=True,
            )
        mlflow.log_metrics({k: v for k, v in row.items() if isinstance(v, float)})
    write_text(row_file, json.dumps(row, indent=2))
    return row


def _stage(stage: str, data: Path, overrides: list[str]) -> None:
    cmd = [
        sys.executable,
        str(ROOT / "pipelines" / f"{stage}.py"),
        "--params",
        "params.yaml",
        f"paths.data={data}",
        f"paths.reports={data / 'reports'}",
        *overrides,
    ]
    print("ablate:", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def _all_maps(data: Path) -> bool:
    return all((data / "augment" / f"{m}.npy").is_file() for m in METHODS)


def prepare(names: list[str]) -> None:
    """Run the data stages for each data setting, skipping what is there already."""
    for name in names:
        flight_set, stride = DATA_SETTINGS[name]
        flights = ABLATE_DIR / f"flights_{flight_set}"
        if not (ROOT / flights / "injected" / "flights.csv").is_file():
            for stage in ("simulate", "inject"):
                _stage(stage, flights, FLIGHT_SETS[flight_set])
        data = ABLATE_DIR / name
        if not (ROOT / data / "folds" / "folds.parquet").is_file() or not _all_maps(ROOT / data):
            (ROOT / data).mkdir(parents=True, exist_ok=True)
            link = ROOT / data / "injected"
            if not link.exists():
                link.symlink_to(
                    Path("..") / flights.name / "injected"
                )  # the stride stages read paths.data/injected
            _stage("stack", data, stride)
            _stage("augment", data, [f"augment.methods=[{','.join(METHODS)}]"])
            _stage("folds", data, [])


def sized_data(size: int, base: str) -> Path:
    return ABLATE_DIR / f"{base}_{size}px"


def prepare_sizes(sizes: list[int], base: str) -> None:
    """Data setting `base`'s SDIs and folds with index maps at each image size (augment stage)."""
    if not sizes:
        return
    prepare([base])
    for size in sizes:
        data = sized_data(size, base)
        if _all_maps(ROOT / data):
            continue
        (ROOT / data).mkdir(parents=True, exist_ok=True)
        for part in ("sdi", "folds"):
            link = ROOT / data / part
            if not link.exists():
                link.symlink_to(Path("..") / base / part)
        _stage(
            "augment",
            data,
            [f"augment.methods=[{','.join(METHODS)}]", f"augment.image_size={size}"],
        )


def factor_of(values: dict[str, Any], base: dict[str, Any]) -> str:
    """The settings where a row differs from the base, as `key=value` (`base` if none)."""
    own, ref = tracking.flatten(values), tracking.flatten(base)
    diff = [f"{k}={own[k]}" for k in own if own[k] != ref.get(k)]
    return ", ".join(diff) or BASE


def base_setting(params: Path) -> dict[str, Any]:
    """The base: the profile's training settings on the first data setting, with BASE_METHOD."""
    return setting(
        load_params(
            params,
            [
                f"paths.data={ABLATE_DIR / next(iter(DATA_SETTINGS))}",
                f"augment.methods=[{BASE_METHOD}]",
            ],
        )
    )


def report(base: dict[str, Any], rows_dir: Path, out_dir: Path) -> pd.DataFrame:
    """reports/ablation.csv and .md from the row files, each row's factor named against `base`."""
    rows = [json.loads(p.read_text()) for p in sorted(rows_dir.glob("*.json"))]
    if not rows:
        raise SystemExit(f"ablate: no rows under {rows_dir}; run `make ablate`")
    df = pd.DataFrame(rows)
    df.insert(0, "factor", [factor_of(json.loads(s), base) for s in df.setting])
    # the base first, then data factors, then training factors, each alphabetical
    order = df.factor.map(lambda f: (f != BASE, not f.startswith("data="), f))
    df = df.loc[sorted(df.index, key=order.get)].reset_index(drop=True)
    splitters = [sp for sp in ("grouped", "random") if f"{sp}_val_acc" in df]
    numbers = [f"{sp}_{k}" for k in ("val_acc", "train_acc", "seconds") for sp in splitters]
    cols = ["factor", *numbers, *[f"{sp}_train_windows" for sp in splitters], "parameters"]
    out_dir.mkdir(parents=True, exist_ok=True)
    df[cols + ["setting"]].to_csv(out_dir / "ablation.csv", index=False)
    shown = df[cols].copy()
    for c in numbers:
        shown[c] = shown[c].map(
            lambda v, c=c: (
                "–" if pd.isna(v) else f"{v:.0f}" if c.endswith("_seconds") else f"{100 * v:.1f}"
            )
        )
    for c in [f"{sp}_train_windows" for sp in splitters]:  # a setting run on one splitter only
        shown[c] = shown[c].map(lambda v: "–" if pd.isna(v) else f"{v:.0f}")
    shown.columns = [c.replace("_", " ") for c in cols]
    base_text = ", ".join(f"{k}={v}" for k, v in tracking.flatten(base).items() if k != "splitters")
    write_text(
        out_dir / "ablation.md",
        "# Ablation: fold-0 validation accuracy [%], one factor at a time from the base\n\n"
        f"Base: {base_text}.\n\nAccuracy of the last epoch on fold 0's validation part (never "
        "the test part); "
        "`grouped` folds hold whole 300 s flight segments out, so overlapping windows cannot "
        "leak (the number "
        "that matters), `random` folds are the paper's shuffled windows. Seconds: wall time of "
        "training and "
        "validation on this machine (2 cores). Data settings (`data=<flights>_stride<s>`) are "
        "flight "
        "minutes (table1: the paper's Table 1 durations, x2/x4: twice/four times) and SDI "
        "stride.\n\n" + shown.to_markdown(index=False) + "\n",
    )
    return df


def parent_run() -> str:
    """The id of the study's parent MLflow run `ablation`: the existing one, so that a rerun
    (which adds only the missing settings) nests them beside the others, or a new one."""
    found = mlflow.search_runs(
        filter_string="tags.stage = 'ablate' and tags.mlflow.runName = 'ablation'",
        order_by=["attributes.start_time ASC"],
        max_results=1,
    )
    if len(found):
        return str(found.run_id.iloc[0])
    with tracking.stage_run("ablation", {}, {"stage": "ablate"}) as parent:
        return parent.info.run_id


def _sweep(params: list[str]) -> None:
    cmd = [sys.executable, str(ROOT / "pipelines" / "ablate.py"), *params]
    print("ablate:", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--params", default="params.yaml", type=Path, help="the base (default: the cpu profile)"
    )
    parser.add_argument(
        "--data", nargs="*", default=list(DATA_SETTINGS), help="data settings to run"
    )
    parser.add_argument(
        "--factors", nargs="*", default=list(TRAINING_FACTORS), help="training factors to sweep"
    )
    parser.add_argument(
        "--sizes", nargs="*", type=int, default=IMAGE_SIZES, help="image sizes to train"
    )
    parser.add_argument(
        "--sizes-on", default=next(iter(DATA_SETTINGS)), help="the data setting of --sizes"
    )
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--out", default="reports", type=Path)
    args = parser.parse_args(argv)
    if not args.report_only:
        prepare(args.data)
        prepare_sizes(args.sizes, args.sizes_on)
        cfg = load_params(args.params)
        tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
        pid = parent_run()
        base_data = f"paths.data={ABLATE_DIR / next(iter(DATA_SETTINGS))}"
        base_method = f"augment={BASE_METHOD}"
        for name in args.data:  # every data setting with the base training
            _sweep([f"paths.data={ABLATE_DIR / name}", base_method, f"tracking.parent_run={pid}"])
        for key in args.factors:  # one Hydra multirun per training factor on the base data
            values = f"{key}={','.join(map(str, TRAINING_FACTORS[key]))}"
            _sweep(
                [
                    "-m",
                    base_data,
                    f"tracking.parent_run={pid}",
                    values,
                    *([base_method] if key != "augment" else []),
                ]
            )
        for size in args.sizes:  # the image size needs its own maps: one folder per size
            _sweep(
                [
                    f"paths.data={sized_data(size, args.sizes_on)}",
                    f"augment.image_size={size}",
                    base_method,
                    f"tracking.parent_run={pid}",
                ]
            )
    table = report(base_setting(args.params), Path(load_params(args.params).ablate.rows), args.out)
    print(table.drop(columns="setting").to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())

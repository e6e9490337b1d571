"""`make ablate`'s table: reports/ablation.csv and .md from the row files its settings wrote,
each row's factor named against the base."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from aerofdc import tracking
from aerofdc.config import Config, tracked
from aerofdc.errors import InputError
from aerofdc.io import digest, write_text


def ablation_setting(cfg: Config) -> dict[str, Any]:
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


def setting_digest(values: dict[str, Any]) -> str:
    """A setting's row file name: a digest of `ablation_setting`'s values."""
    return digest(values, 16)


BASE = "base"  # the factor of the base's row


def factor_of(values: dict[str, Any], base: dict[str, Any]) -> str:
    """The settings where a row differs from the base, as `key=value` (`base` if none)."""
    own, ref = tracking.flatten(values), tracking.flatten(base)
    diff = [f"{k}={own[k]}" for k in own if own[k] != ref.get(k)]
    return ", ".join(diff) or BASE


def _percent_or_seconds(column: str, value: float) -> str:
    if pd.isna(value):
        return "–"
    return f"{value:.0f}" if column.endswith("_seconds") else f"{100 * value:.1f}"


def report(base: dict[str, Any], rows_dir: Path, out_dir: Path) -> pd.DataFrame:
    """reports/ablation.csv and .md from the row files, each row's factor named against `base`."""
    rows = [json.loads(p.read_text()) for p in sorted(rows_dir.glob("*.json"))]
    if not rows:
        raise InputError(f"{rows_dir}: no rows; run `make ablate`")
    df = pd.DataFrame(rows)
    df.insert(0, "factor", [factor_of(json.loads(s), base) for s in df.setting])
    # the base first, then data factors, then training factors, each alphabetical
    order = df.factor.map(lambda f: (f != BASE, not f.startswith("data="), f))
    df = df.loc[sorted(df.index, key=order.get)].reset_index(drop=True)
    splitters = [sp for sp in ("grouped", "random") if f"{sp}_val_acc" in df]
    numbers = [f"{sp}_{k}" for k in ("val_acc", "train_acc", "seconds") for sp in splitters]
    windows = [f"{sp}_train_windows" for sp in splitters]
    cols = ["factor", *numbers, *windows, "parameters"]
    out_dir.mkdir(parents=True, exist_ok=True)
    df[cols + ["setting"]].to_csv(out_dir / "ablation.csv", index=False)
    shown = df[cols].copy()
    for c in numbers:
        shown[c] = shown[c].map(lambda v, c=c: _percent_or_seconds(c, v))
    for c in windows:  # a setting run on one splitter only
        shown[c] = shown[c].map(lambda v: "–" if pd.isna(v) else f"{v:.0f}")
    shown.columns = [c.replace("_", " ") for c in cols]
    base_text = ", ".join(f"{k}={v}" for k, v in tracking.flatten(base).items() if k != "splitters")
    write_text(
        out_dir / "ablation.md",
        "# Ablation: fold-0 validation accuracy [%], one factor at a time from the base\n\n"
        f"Base: {base_text}.\n\n"
        "Accuracy of the last epoch on fold 0's validation part (never the test part); "
        "`grouped` folds hold whole 300 s flight segments out, so overlapping windows cannot "
        "leak (the number that matters), `random` folds are the paper's shuffled windows. "
        "Seconds: wall time of training and validation on this machine (2 cores). Data "
        "settings (`data=<flights>_stride<s>`) are flight minutes (table1: the paper's "
        "Table 1 durations, x2/x4: twice/four times) and SDI stride.\n\n"
        + shown.to_markdown(index=False)
        + "\n",
    )
    return df

"""DVC stage `stack`: cut every injected flight into 30 s windows and stack 15x31 SDIs.

Writes the SDI store that every later stage reads (format fixed, see docs/method.md, "SDIs and
labels"): data/sdi/sdi.npy float32 [N,15,31], data/sdi/labels.npy int64 [N],
data/sdi/meta.parquet (one row per window), plus reports/sdi_examples.png (cf. paper Fig. 4) and
reports/sdi_classes.csv (windows per class and flight).
"""

import logging
import time

import numpy as np
import pandas as pd

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.data.sdi import check_sdi, stack_flight
from aerofdc.io import atomic_dir, write_array, write_table
from aerofdc.report.sdi_figures import plot_sdi_examples

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    check_sdi(cfg)
    art = Artifacts.of(cfg)
    source = art.injected
    art.require(source / "flights.csv", "inject")
    flights = pd.read_csv(source / "flights.csv")
    faults = pd.read_parquet(source / "faults.parquet")
    images, labels, metas = [], [], []
    started = time.perf_counter()
    for row in flights.itertuples():
        sdi, y, meta = stack_flight(
            pd.read_parquet(source / f"{row.flight}.parquet"),
            faults[faults.flight == row.flight],
            aircraft=row.aircraft,
            flight=row.flight,
            stride_s=cfg.sdi.stride_s,
            min_fault_s=cfg.sdi.min_fault_s,
            segment_s=cfg.sdi.segment_s,
        )
        images.append(sdi)
        labels.append(y)
        metas.append(meta)
    sdi, y = np.concatenate(images), np.concatenate(labels)
    meta = pd.concat(metas, ignore_index=True)
    elapsed = time.perf_counter() - started
    with atomic_dir(art.sdi) as out:
        write_array(sdi, out / "sdi.npy")
        write_array(y, out / "labels.npy")
        write_table(meta, out / "meta.parquet")
    plot_sdi_examples(sdi, y, art.report("stack", "examples"), meta)
    counts = pd.crosstab(meta["flight"], meta["case"]).reindex(
        columns=range(len(CLASS_NAMES)), fill_value=0
    )
    counts.columns = [f"{c}:{CLASS_NAMES[c]}" for c in counts.columns]
    counts.loc["total"] = counts.sum()
    counts.to_csv(art.report("stack", "classes"))
    log.info(
        f"{len(y)} SDIs from {len(flights)} flights in {elapsed:.1f} s "
        f"({len(y) / max(elapsed, 1e-9):.0f} SDIs/s); {int(meta.fully_covered.sum())} fully "
        "covered by a drift"
    )
    log.info("\n%s", counts.to_string())

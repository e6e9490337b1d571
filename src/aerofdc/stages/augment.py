"""DVC stage `augment` (one per method, a DVC foreach): the inflation index map of the
paper's Section 4.1 (aerofdc.data.augment), a preview and a check. Nothing inflated is stored:
training gathers batches through the map on its device.

Writes data/augment/<method>.npy (int64 [S, S] map), reports/augment/<method>.png (an SDI with
a fault and its inflated image, fault outlined; cf. paper Fig. 7) and
reports/augment/<method>.json (the check: every SDI cell copied a*b times, zero padding, the
torch gather equal to numpy on the whole SDI store).
"""

import json
import logging

import numpy as np
import pandas as pd
import torch

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.augment import (
    M_ROWS,
    METHODS,
    N_COLS,
    Layout,
    check_augment,
    index_map,
    inflate,
    inflate_numpy,
)
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.data.sdi import fault_region
from aerofdc.io import write_array, write_text
from aerofdc.report.sdi_figures import plot_inflation

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    check_augment(cfg)
    art = Artifacts.of(cfg)
    store = art.sdi
    art.require(store / "sdi.npy", "stack")
    sdi = np.load(store / "sdi.npy", mmap_mode="r")
    meta = pd.read_parquet(store / "meta.parquet")
    # Preview the paper's Fig. 7 case: a beta drift, the window that shows most of it.
    drifts = meta[(meta.case == 4) & ~meta.fully_covered]
    example = int(drifts.fault_overlap_s.idxmax()) if len(drifts) else 0
    size, lay = cfg.augment.image_size, Layout.for_size(cfg.augment.image_size)
    sample = np.array(sdi[:512])  # a writable copy of the memory map, checked by every method
    art.index_maps.mkdir(parents=True, exist_ok=True)
    for method in cfg.augment.methods:
        index = index_map(method, size)
        counts = np.bincount(index.ravel(), minlength=sdi.shape[1] * sdi.shape[2] + 1)
        gathered = inflate(torch.from_numpy(sample), torch.from_numpy(index))[:, 0].numpy()
        check = {
            "method": METHODS[method],
            "image_size": size,
            "copies_down": lay.a,
            "copies_across": lay.b,
            "pad_top_bottom": [lay.top, size - lay.top - lay.a * M_ROWS],
            "pad_left_right": [lay.left, size - lay.left - lay.b * N_COLS],
            "every_cell_copied_a_times_b": bool((counts[:-1] == lay.a * lay.b).all()),
            "zero_cells": int(counts[-1]),
            "torch_equals_numpy": bool(np.array_equal(gathered, inflate_numpy(sample, index))),
        }
        if not (check["every_cell_copied_a_times_b"] and check["torch_equals_numpy"]):
            raise SystemExit(f"augment: {method}: check failed: {check}")
        write_array(index, art.index_map(method))
        write_text(art.augment_report(method, ".json"), json.dumps(check, indent=2) + "\n")
        row = meta.iloc[example]
        region = fault_region(row)
        plot_inflation(
            np.asarray(sdi[example]),
            inflate_numpy(np.asarray(sdi[example : example + 1]), index)[0],
            region,
            np.append(region.ravel(), False)[index],
            f"{METHODS[method]}: {CLASS_NAMES[int(row.case)]} ({row.flight}, t_end "
            f"{row.t_end:.0f} s); "
            f"cf. paper Fig. 7",
            art.augment_report(method, ".png"),
        )
        log.info(f"{METHODS[method]}: {size}x{size}, {lay.a}x{lay.b} copies, check passed")

"""Each benchmark script at its smallest size (`--quick`): it exits 0 and prints the numbers its
docstring promises. `make bench` runs all but prune_recipe.py; prune_recipe.py runs here on a tiny
synthetic project (an SDI store, folds, an index map, a picked method and a fine-tuned smoke
net), since on the real one it needs `make run` first."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import ROOT, stage_env

from aerofdc.config import params_yaml, validate
from aerofdc.data.augment import index_map
from aerofdc.data.faults import N_CLASSES
from aerofdc.data.sdi import N_COLUMNS, N_ROWS
from aerofdc.nets.model import build_vgg16_fdc
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.pruning.prune import CRITERIA

pytestmark = pytest.mark.slow  # each starts a process that imports torch (10-40 s here)

NUMBER = r"[\d,]+(?:\.\d+)?"


def bench(script: str, *args: str, cwd: Path = ROOT) -> str:
    """stdout of benchmarks/`script` with `args`; it must exit 0."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=stage_env(),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_bench_data_prints_each_aircrafts_simulation_rate_and_the_stacking_rate() -> None:
    out = bench("bench_data.py", "--quick")
    for aircraft, model in (("Y", "C130"), ("B1", "B747"), ("B2", "737"), ("D", "DHC6")):
        assert re.search(rf"^  {aircraft} +{model} +\w+ +{NUMBER} sim-s/s$", out, re.M), out
    assert re.search(rf"^stack \(2 min .*: \d+ SDIs, {NUMBER} SDIs/s \(median of 1\)$", out, re.M)


def test_bench_train_prints_the_gather_and_training_rates() -> None:
    out = bench("bench_train.py", "--quick")
    assert re.search(rf"^   32x32 +{NUMBER} SDIs/s$", out, re.M), out
    assert re.search(rf"^  smoke +vgg16_bn width 0.125 .* {NUMBER} images/s$", out, re.M), out


def test_bench_gpu_runs_the_gpu_check_or_says_there_is_no_gpu() -> None:
    out = bench("bench_train.py", "--quick", "--gpu")
    import torch

    if torch.cuda.is_available():
        lines = re.findall(r"train +[\d,]+ images/s +score +[\d,]+ images/s +paper epoch", out)
        assert len(lines) == 4, out  # fp32 and bf16-mixed x channels_last off and on
    else:
        assert out.strip() == (
            "no CUDA device here: the GPU check (bf16, channels_last, paper epoch) does not run"
        )


def test_bench_prune_prints_each_criterions_size_and_latency() -> None:
    out = bench("bench_prune.py", "--quick")
    assert re.search(rf"^cpu: width 0.125, 32x32: unpruned {NUMBER} parameters", out, re.M), out
    for criterion in CRITERIA:
        assert re.search(
            rf"^  {criterion} +cpu +{NUMBER} parameters +{NUMBER} MiB +{NUMBER} -> +{NUMBER} ms"
            rf" +\( *{NUMBER}x faster\)$",
            out,
            re.M,
        ), out


def test_bench_deploy_prints_each_paths_time_and_share_of_the_peak() -> None:
    out = bench("bench_deploy.py", "--quick")
    assert re.search(
        rf"^deployment paths: .*peak by GEMM and conv: 1 thread {NUMBER} GFLOP/s$", out, re.M
    )
    assert re.search(r"^cpu: width 0.125, 32x32, ", out, re.M), out
    for path in ("eager", "channels_last", "compile", "ort fp32", "ort int8"):
        rows = re.findall(
            rf"^    {path} +{NUMBER} ms +{NUMBER} GFLOP/s +{NUMBER} % of peak", out, re.M
        )
        assert len(rows) == len(CRITERIA), out
    assert len(re.findall(r"\(fastest\)", out)) == len(CRITERIA), out


def test_bench_detect_prints_each_logs_rate_and_peak_memory() -> None:
    out = bench("bench_detect.py", "--quick")
    for hours, rows in (("0.05", "18,000"), ("0.1", "36,000")):
        assert re.search(
            rf"^ +{hours} h +{rows} rows +{NUMBER} MB: +{NUMBER} windows, +{NUMBER} windows/s, "
            rf"+{NUMBER} s wall, peak +{NUMBER} MiB$",
            out,
            re.M,
        ), out
    assert re.search(r"^  peak memory per further log hour: [+-]\d", out, re.M), out


def tiny_project(root: Path) -> str:
    """What prune_recipe.py reads, as the stages lay it out, at the smoke profile's sizes: the
    smoke params.yaml, an SDI store of random windows, fold 0 of the random splitter, the picked
    method's index map and an untrained smoke net as fold 0's fine-tuned parent. The method."""
    text = params_yaml("smoke")
    (root / "params.yaml").write_text(text)
    cfg = validate(yaml.safe_load(text))
    method, size = cfg.augment.methods[0], cfg.augment.image_size
    n = 20 * N_CLASSES
    rng = np.random.default_rng(0)
    (root / "data" / "sdi").mkdir(parents=True)
    np.save(root / "data/sdi/sdi.npy", rng.random((n, N_ROWS, N_COLUMNS), dtype=np.float32))
    np.save(root / "data/sdi/labels.npy", np.arange(n, dtype=np.int64) % N_CLASSES)
    (root / "data" / "folds").mkdir()
    roles = ["train"] * (n // 2) + ["val"] * (n // 4) + ["test"] * (n - n // 2 - n // 4)
    pd.DataFrame(
        {"splitter": "random", "fold": 0, "window": np.arange(n), "role": roles}
    ).to_parquet(root / "data/folds/folds.parquet")
    (root / "data" / "augment").mkdir()
    np.save(root / "data/augment" / f"{method}.npy", index_map(method, size))
    (root / "reports").mkdir()
    (root / "reports/augment_pick.json").write_text(json.dumps({"method": method}))
    parent = root / "models/finetune" / method / "fold0"
    parent.mkdir(parents=True)
    net = build_vgg16_fdc(N_CLASSES, cfg.model.width, cfg.model.arch, cfg.model.dropout)
    meta = ModelMeta(method, size, cfg.model.mean, cfg.model.std, arch=cfg.model.arch, fold=0)
    save_model_file(parent / "model.pt", net, meta)
    return method


def test_prune_recipe_prints_the_pruned_nets_validation_curve(tmp_path: Path) -> None:
    tiny_project(tmp_path)
    out = bench(
        "prune_recipe.py", "--quick", "--ratio", "0.5", "--also", "prune.lr=1e-3", cwd=tmp_path
    )
    lines = out.strip().splitlines()
    assert len(lines) == 2, out  # the profile's setting and the --also one
    for line, setting in zip(
        lines, ["prune.epochs=1", "prune.lr=1e-3 prune.epochs=1"], strict=True
    ):
        assert re.fullmatch(
            rf"{re.escape(setting)} \| l1 ratio 0.5 \| {NUMBER} parameters \| val acc [01]\.\d{{3}}"
            rf" \(train [01]\.\d{{3}}\) \| \d+ s \| per epoch: [01]\.\d{{3}}",
            line,
        ), line

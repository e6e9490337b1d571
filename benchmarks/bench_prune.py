"""Benchmark of pruning on this machine (run: `make bench`).

For the paper's full-width VGG16-FDC at 224x224 and the cpu profile's 1/8-width net at 32x32:
prune by each criterion at a uniform ratio (default 0.898, which leaves about the paper's
1.39 M parameters at full width) and print parameters, file size and batch-1 latency before and
after, the pair timed alternately in this process (median of rounds of median-of-runs), on the
CPU and on a GPU when there is one. Weights are random: latency does not depend on them.
`--quick`: the cpu profile's net alone, one round of 2 runs, to check that the benchmark runs.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import torch

from aerofdc.nets.latency import paired_latency
from aerofdc.nets.model import build_vgg16_fdc, count_parameters
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.pruning.prune import CRITERIA, importance_for, prune


def file_mib(model: torch.nn.Module, folder: Path, size: int) -> float:
    """The size of `model`'s model file [MiB] (its metadata a few hundred bytes of it)."""
    path = folder / "m.pt"
    save_model_file(path, model, ModelMeta("all_repeat", size, mean=0.449, std=0.226))
    return path.stat().st_size / 2**20


def pruned_copy(
    before: torch.nn.Module, criterion: str, ratio: float, size: int
) -> torch.nn.Module:
    """A copy of `before` (a VGG16-FDC of random weights) pruned at `ratio` by `criterion`,
    in eval mode (taylor scores one random batch: the weights are random anyway)."""
    after = copy.deepcopy(before)
    x = torch.randn(4, 1, size, size)
    importance = importance_for(criterion)
    if criterion == "taylor":
        importance.accumulate(after, [(x, torch.randint(0, 10, (4,)))])
    return prune(after, importance, ratio, x[:1]).eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratio", type=float, default=0.898)
    parser.add_argument("--runs", type=int, help="timed runs per round (3 rounds; default 10)")
    parser.add_argument("--quick", action="store_true", help="the smallest size (a check)")
    args = parser.parse_args()
    runs, rounds = (args.runs or 2, 1) if args.quick else (args.runs or 10, 3)
    nets = [("paper", 1.0, 224), ("cpu", 0.125, 32)]
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(
        f"pruning latency: batch 1, median of {rounds} rounds x {runs} runs after 3 warm-up, "
        f"{torch.get_num_threads()} CPU threads, ratio {args.ratio}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for label, width, size in nets[1:] if args.quick else nets:
            before = build_vgg16_fdc(width=width).eval()
            mib = file_mib(before, Path(tmp), size)
            print(
                f"{label}: width {width}, {size}x{size}: unpruned {count_parameters(before):,} "
                "parameters, "
                f"{mib:.1f} MiB"
            )
            for criterion in CRITERIA:
                after = pruned_copy(before, criterion, args.ratio, size)
                for device in devices:
                    b, a = paired_latency(before, after, size, runs, 3, rounds, device)
                    print(
                        f"  {criterion:6s} {device:4s} {count_parameters(after):>10,} parameters "
                        f"{file_mib(after, Path(tmp), size):7.2f} MiB  {b:8.2f} -> {a:6.2f} ms  "
                        f"({b / a:5.1f}x faster)"
                    )
                    before.cpu(), after.cpu()


if __name__ == "__main__":
    main()

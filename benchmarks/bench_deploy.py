"""Benchmark of the ways to run a pruned net on this CPU (run: `make bench`).

For the pruned net of every criterion, batch 1, at 1 and 2 threads, five paths: torch eager,
torch eager in `channels_last`, `torch.compile` (inductor), ONNX Runtime fp32 and ONNX Runtime
int8 (static QDQ quantisation, aerofdc.deploy.onnxfile.quantise). Two sizes:

- `paper`: full-width VGG16-FDC at 224x224 pruned at `--ratio` (0.898: about the paper's
  1.39 M parameters), random weights (timed only: speed does not depend on them), beside the
  unpruned net in torch eager, timed in the same rounds;
- `cpu`: the nets `make run` trained (models/pruned/<criterion>/near_fold0.pt, else
  fold0.pt), with their accuracy on fold 0's test part in torch and in int8 (int8 calibrated
  on training windows of the fold, as `aerofdc export --int8` does); skipped where there are
  none.

All paths of all nets of one size, and the unpruned net, are timed in the same alternating
rounds in this process (the median of each round's median of `--runs` runs after warm-up, then
the median over rounds), so their ratios hold when the machine's speed drifts, and every
criterion's speed-up is over one measurement of the unpruned net. Beside each time: GFLOP/s
(2 x Torch-Pruning's MACs per pass) as a share of this CPU's peak at that thread count,
measured by micro-benchmarks of dense kernels (`peak_gflops`: a 4096^2 GEMM and a VGG-sized
3x3 conv, the best of them). `--quick`: the cpu size only (untrained nets of its width where
`make run` has not run), 1 thread, 5 runs, one round, to check that it runs.
`--out FILE.csv` also writes one row per net, thread count and path (what README's results
quote: `make bench-deploy` writes reports/deploy.csv).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import pandas as pd
import torch
from bench_prune import pruned_copy
from torch import nn

from aerofdc.artifacts import Artifacts
from aerofdc.config import load_params
from aerofdc.deploy.onnxfile import calibration_images, fold_windows, quantise
from aerofdc.io import write_text
from aerofdc.nets.evaluate import count_macs
from aerofdc.nets.model import build_vgg16_fdc, count_parameters
from aerofdc.nets.modelfile import ModelMeta, load_model_file, net_input
from aerofdc.nets.onnxgraph import OnnxNet, to_onnx
from aerofdc.pruning.prune import CRITERIA

PATHS = ("eager", "channels_last", "compile", "ort fp32", "ort int8")
Run = Callable[[], object]
K = TypeVar("K", bound=Hashable)  # what names a timed path
ROWS: list[dict[str, object]] = []  # what --out writes


def peak_gflops(threads: int, runs: int = 10) -> float:
    """This CPU's peak fp32 GFLOP/s at `threads` threads, as dense kernels reach it: the best of
    torch.mm on two 4096 x 4096 matrices and a 3x3 conv of 512 to 512 channels on 28 x 28
    (VGG16's conv4 block at 224 x 224), each the best of `runs`."""
    torch.set_num_threads(threads)
    a, b = torch.randn(4096, 4096), torch.randn(4096, 4096)
    conv, x = nn.Conv2d(512, 512, 3, padding=1).eval(), torch.randn(1, 512, 28, 28)
    kernels = [
        (lambda: torch.mm(a, b), 2 * 4096**3),
        (lambda: conv(x), 2 * 512 * 512 * 9 * 28 * 28),
    ]
    best = 0.0
    with torch.inference_mode():
        for run, flops in kernels:
            for _ in range(3):
                run()
            for _ in range(runs):
                started = time.perf_counter()
                run()
                best = max(best, flops / (time.perf_counter() - started) / 1e9)
    return best


def runners(net: nn.Module, size: int, threads: int, int8: Path, fp32: Path) -> dict[str, Run]:
    """Each path's one batch-1 forward pass (inference mode for torch)."""
    x = torch.zeros(1, 1, size, size)
    last = copy.deepcopy(net).eval().to(memory_format=torch.channels_last)
    x_last = x.contiguous(memory_format=torch.channels_last)
    compiled = torch.compile(copy.deepcopy(net).eval())
    ort_fp32, ort_int8 = OnnxNet(fp32, threads), OnnxNet(int8, threads)

    def torch_run(model: Callable[[torch.Tensor], torch.Tensor], inp: torch.Tensor) -> Run:
        def run() -> object:
            with torch.inference_mode():
                return model(inp)

        return run

    return {
        "eager": torch_run(net.eval(), x),
        "channels_last": torch_run(last, x_last),
        "compile": torch_run(compiled, x),
        "ort fp32": lambda: ort_fp32(x),
        "ort int8": lambda: ort_int8(x),
    }


def timed(paths: dict[K, Run], runs: int, warmup: int, rounds: int) -> dict[K, float]:
    """Median [ms] per path over `rounds` alternating rounds of median-of-`runs`."""
    for run in paths.values():
        for _ in range(warmup):
            run()
    per_round: dict[K, list[float]] = {name: [] for name in paths}
    for _ in range(rounds):
        for name, run in paths.items():
            times = []
            for _ in range(runs):
                started = time.perf_counter()
                run()
                times.append(time.perf_counter() - started)
            per_round[name].append(1000 * statistics.median(times))
    return {name: float(np.median(ms)) for name, ms in per_round.items()}


def accuracy(
    predict: Callable[[torch.Tensor], torch.Tensor], images: torch.Tensor, labels: np.ndarray
) -> float:
    with torch.inference_mode():
        answers = torch.cat(
            [predict(images[i : i + 500]).argmax(1) for i in range(0, len(images), 500)]
        )
    return float((answers.numpy() == labels).mean())


def trained_nets(params: str) -> tuple[dict[str, tuple[nn.Module, ModelMeta]], Artifacts | None]:
    """criterion -> (net, metadata) of the cpu profile's pruned nets, where make run wrote them."""
    try:
        art = Artifacts.of(load_params(params))
    except Exception:  # no params.yaml: nothing trained here
        return {}, None
    out = {}
    for criterion in CRITERIA:
        folder = art.models / "pruned" / criterion
        for name in ("near_fold0.pt", "fold0.pt"):
            if (folder / name).is_file():
                out[criterion] = load_model_file(folder / name)
                break
    return out, art


def test_part(art: Artifacts, meta: ModelMeta) -> tuple[torch.Tensor, np.ndarray]:
    """The model's fold's test part: its images as the net takes them, and their labels."""
    assert meta.splitter is not None and meta.fold is not None  # the pipeline's nets say
    sdi, labels, test = fold_windows(meta, art, "test")
    return net_input(np.asarray(sdi[test]), meta), labels[test]


def line(label: str, ms: float, flops: float, peak: float, extra: str = "") -> str:
    gflops = flops / (ms / 1000) / 1e9
    share = 100 * gflops / peak
    return f"    {label:14s} {ms:9.3f} ms  {gflops:8.2f} GFLOP/s  {share:5.1f} % of peak{extra}"


@dataclass
class Net:
    """One net to time: its ONNX graphs (fp32, int8) and, for a trained one, its accuracy."""

    label: str
    net: nn.Module
    fp32: Path
    int8: Path
    flops: int  # 2 x MACs per batch-1 pass
    torch_acc: float = float("nan")
    int8_acc: float = float("nan")


def prepared(
    label: str,
    net: nn.Module,
    size: int,
    calibration: np.ndarray,
    folder: Path,
    test: tuple[torch.Tensor, np.ndarray] | None = None,
) -> Net:
    """`net` exported to ONNX and quantised under `folder`, its accuracy on `test` measured."""
    flops = 2 * count_macs(net, size)
    print(f"  {label}: {count_parameters(net):,} parameters, {flops / 2e6:,.1f} M MACs")
    folder.mkdir(parents=True)
    fp32 = to_onnx(net, torch.zeros(2, 1, size, size), folder)
    out = Net(label, net.eval(), fp32, quantise(fp32, folder, calibration), flops)
    if test is not None:
        images, labels = test
        out.torch_acc = accuracy(net.eval(), images, labels)
        out.int8_acc = accuracy(OnnxNet(out.int8), images, labels)
        print(
            f"    accuracy on fold 0's test part ({len(labels):,} windows): torch "
            f"{100 * out.torch_acc:.2f} %, ort int8 {100 * out.int8_acc:.2f} % "
            f"({100 * (out.int8_acc - out.torch_acc):+.2f} points)"
        )
    return out


def bench_size(
    nets: list[Net],
    size: int,
    threads: list[int],
    peaks: dict[int, float],
    args: argparse.Namespace,
    unpruned: nn.Module | None = None,
) -> None:
    """Every path of every net of one size, and the unpruned net in eager where given, timed
    in the same alternating rounds: each ratio to the unpruned net is over one measurement of
    it, taken while the pruned nets were."""
    x = torch.zeros(1, 1, size, size)
    for n in threads:
        torch.set_num_threads(n)
        paths: dict[tuple[str, str], Run] = {}
        for net in nets:
            for name, run in runners(net.net, size, n, net.int8, net.fp32).items():
                paths[(net.label, name)] = run
        if unpruned is not None:
            paths[("unpruned", "eager")] = lambda: unpruned(x)
        with torch.inference_mode():
            ms = timed(paths, args.runs, args.warmup, args.rounds)
        base = ms.get(("unpruned", "eager"), float("nan"))
        print(f"   {n} thread{'s' if n > 1 else ''} (peak {peaks[n]:.1f} GFLOP/s):")
        if unpruned is not None:
            print(line("unpruned eager", base, 2 * count_macs(unpruned, size), peaks[n]))
        for net in nets:
            print(f"   {net.label}:")
            fastest = min(PATHS, key=lambda name: ms[(net.label, name)])
            for name in PATHS:
                took = ms[(net.label, name)]
                extra = " (fastest)" if name == fastest else ""
                if unpruned is not None and name == fastest:
                    extra += f", {base / took:.1f}x the unpruned net in eager"
                print(line(name, took, net.flops, peaks[n], extra))
                gflops = net.flops / (took / 1000) / 1e9
                ROWS.append(
                    {
                        "size": label_size(size),
                        "criterion": net.label,
                        "parameters": count_parameters(net.net),
                        "macs": net.flops // 2,
                        "threads": n,
                        "path": name,
                        "ms": round(took, 4),
                        "gflops": round(gflops, 3),
                        "peak_gflops": round(peaks[n], 2),
                        "share_of_peak": round(gflops / peaks[n], 4),
                        "x_unpruned_eager": round(base / took, 2),
                        "unpruned_eager_ms": round(base, 3),
                        "torch_test_acc": round(net.torch_acc, 4),
                        "int8_test_acc": round(net.int8_acc, 4),
                    }
                )


def label_size(size: int) -> str:
    return "paper" if size == 224 else "cpu"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratio", type=float, default=0.898)
    parser.add_argument("--runs", type=int, default=50, help="timed runs per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--quick", action="store_true", help="the smallest size (a check)")
    parser.add_argument("--out", type=Path, help="also write the rows to this CSV file")
    args = parser.parse_args()
    threads = [1] if args.quick else [1, 2]
    if args.quick:
        args.runs, args.rounds, args.warmup = 5, 1, 2
    peaks = {n: peak_gflops(n) for n in threads}
    print(
        f"deployment paths: batch 1, median of {args.rounds} alternating rounds x {args.runs} runs "
        f"after {args.warmup} warm-up; peak by GEMM and conv: "
        + ", ".join(f"{n} thread{'s' if n > 1 else ''} {p:.1f} GFLOP/s" for n, p in peaks.items())
    )
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        if not args.quick:
            print(f"paper: full width, 224x224, ratio {args.ratio}, random weights (timed only)")
            unpruned = build_vgg16_fdc(width=1.0).eval()
            calibration = rng.standard_normal((16, 1, 224, 224)).astype(np.float32)
            nets = [
                prepared(
                    c,
                    pruned_copy(unpruned, c, args.ratio, 224),
                    224,
                    calibration,
                    Path(tmp) / f"paper-{c}",
                )
                for c in CRITERIA
            ]
            bench_size(nets, 224, threads, peaks, args, unpruned=unpruned)
        trained, art = trained_nets(args.params)
        print("cpu: width 0.125, 32x32, " + ("the trained pruned nets" if trained else "untrained"))
        nets = []
        for criterion in CRITERIA:
            folder = Path(tmp) / f"cpu-{criterion}"
            if criterion in trained and art is not None:
                net, meta = trained[criterion]
                calibration = calibration_images(meta, art)
                nets.append(prepared(criterion, net, 32, calibration, folder, test_part(art, meta)))
            elif not trained:
                net = pruned_copy(build_vgg16_fdc(width=0.125).eval(), criterion, 0.8, 32)
                calibration = rng.standard_normal((16, 1, 32, 32)).astype(np.float32)
                nets.append(prepared(criterion, net, 32, calibration, folder))
        bench_size(nets, 32, threads, peaks, args)
    if args.out is not None:
        write_text(args.out, pd.DataFrame(ROWS).to_csv(index=False))
        print(f"rows: {args.out}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()

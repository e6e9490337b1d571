"""Inference latency as the project reports it: batch 1, after warm-up, median of many runs,
with the thread count stated; an unpruned net and its pruned child are measured alternately
in one process, so their ratio holds even when the machine's speed drifts."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from aerofdc.config import Evaluate


@torch.inference_mode()
def latency_ms(
    model: nn.Module,
    size: int,
    runs: int = 50,
    warmup: int = 10,
    device: torch.device | str = "cpu",
) -> float:
    """Median wall time [ms] of one forward pass on a 1 x 1 x size x size input."""
    device = torch.device(device)
    model = model.eval().to(device)
    x = torch.zeros(1, 1, size, size, device=device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for _ in range(warmup):
        model(x)
    sync()
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        model(x)
        sync()
        times.append(time.perf_counter() - started)
    return 1000 * statistics.median(times)


def paired_latency(
    before: nn.Module,
    after: nn.Module,
    size: int,
    runs: int,
    warmup: int,
    rounds: int = 3,
    device: str = "cpu",
) -> tuple[float, float]:
    """Median latency [ms] of both nets, in alternating rounds (the median of round medians)."""
    b, a = [], []
    for _ in range(rounds):
        b.append(latency_ms(before, size, runs, warmup, device))
        a.append(latency_ms(after, size, runs, warmup, device))
    return float(np.median(b)), float(np.median(a))


def onnx_latency(net: nn.Module, size: int, runs: int, warmup: int) -> float:
    """Median batch-1 latency [ms] of `net` exported to ONNX (as `aerofdc export` writes it) and
    run by ONNX Runtime on the CPU, with torch's thread count."""
    from aerofdc.nets.onnxgraph import OnnxNet, to_onnx

    with tempfile.TemporaryDirectory() as tmp:
        graph = to_onnx(net, torch.zeros(1, 1, size, size), Path(tmp))
        return latency_ms(OnnxNet(graph, torch.get_num_threads()), size, runs, warmup)


def latencies(
    ev: Evaluate, before: nn.Module, after: nn.Module, size: int
) -> tuple[dict[str, float], dict[str, float]]:
    """Latency [ms] of the unpruned net and its pruned child at `size` and every
    `evaluate.latency_sizes`, on the CPU (and CUDA where present), measured alternately; with
    `evaluate.onnx` the child's ONNX Runtime latency too."""
    b: dict[str, float] = {}
    a: dict[str, float] = {}
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        for s in dict.fromkeys([size, *ev.latency_sizes]):
            suffix = (
                ""
                if (s == size and device == "cpu")
                else f"_{s}"
                if device == "cpu"
                else f"_{device}_{s}"
            )
            b[f"latency_ms{suffix}"], a[f"latency_ms{suffix}"] = paired_latency(
                before, after, s, ev.latency_runs, ev.latency_warmup, device=device
            )
    before.cpu(), after.cpu()
    if ev.onnx:
        a["onnx_latency_ms"] = onnx_latency(after, size, ev.latency_runs, ev.latency_warmup)
    return b, a

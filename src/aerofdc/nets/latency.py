"""Inference latency as the project reports it: batch 1, after warm-up, median of many runs."""

from __future__ import annotations

import statistics
import time

import torch
from torch import nn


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

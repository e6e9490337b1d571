"""Evaluation of model files on a fold's test part: accuracy, per-class scores, confusion
matrix, footprint (parameters, file size, MACs) and latency, for an unpruned net and its pruned
child side by side in one process, plus the paper's Table 5.

Latency is batch 1, after warm-up, the median of many runs, with the thread count stated;
each before/after pair is measured alternately in the same process, so the ratio holds even
when the machine's speed drifts.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
import torch_pruning as tp
from sklearn.metrics import confusion_matrix, precision_recall_fscore_support
from torch import nn

from aerofdc.data.faults import N_CLASSES, majority_rate
from aerofdc.nets.latency import latency_ms
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import ModelMeta, net_input


@torch.inference_mode()
def predict(net: nn.Module, meta: ModelMeta, sdi: np.ndarray, batch: int = 500) -> np.ndarray:
    """Class probabilities [N, 10] for SDIs [N, 15, 31], inflated and normalised as in training."""
    net = net.eval()
    out = []
    for start in range(0, len(sdi), batch):
        out.append(torch.softmax(net(net_input(sdi[start : start + batch], meta)), dim=1).numpy())
    return np.concatenate(out) if out else np.zeros((0, N_CLASSES), dtype=np.float32)


def scores(labels: np.ndarray, predicted: np.ndarray) -> dict[str, Any]:
    """Accuracy, macro-F1, per-class precision/recall/F1/support and the confusion matrix.

    Macro-F1 is the project's one definition, the one torchmetrics' macro average gives in
    training: the mean F1 over the classes present in the targets or the predictions (a class
    present but never predicted, or predicted but absent, scores 0; one absent from both is
    left out rather than counted as 0)."""
    classes = list(range(N_CLASSES))
    precision, recall, f1, support = precision_recall_fscore_support(
        labels, predicted, labels=classes, zero_division=0
    )
    present = np.isin(classes, np.concatenate([labels, predicted]))
    return {
        "accuracy": float((labels == predicted).mean()),
        "macro_f1": float(f1[present].mean()) if present.any() else 0.0,
        "per_class": pd.DataFrame(
            {
                "class": classes,
                "precision": precision,
                "recall": recall,
                "f1": f1,
                "support": support,
            }
        ),
        "confusion": confusion_matrix(labels, predicted, labels=classes),
    }


def split_scores(labels: np.ndarray, predicted: np.ndarray, covered: np.ndarray) -> dict[str, Any]:
    """A test part's row of the generalize stage: windows, accuracy, macro-F1, the accuracy
    without the windows a drift fully covers (`covered`: they look clean after row
    normalisation), how many those are, and the majority-class rate."""
    s, kept = scores(labels, predicted), ~covered
    return {
        "test_windows": len(labels),
        "accuracy": s["accuracy"],
        "macro_f1": s["macro_f1"],
        "accuracy_without_fully_covered": float((labels[kept] == predicted[kept]).mean()),
        "fully_covered_windows": int(covered.sum()),
        "majority_rate": majority_rate(labels),
    }


def footprint(net: nn.Module, path: Path, size: int) -> dict[str, float]:
    """Parameters, file size (bytes, MiB = 2^20 bytes, MB = 10^6 bytes) and MACs at `size`."""
    macs, _ = tp.utils.count_ops_and_params(net, torch.zeros(1, 1, size, size))
    nbytes = path.stat().st_size
    return {
        "parameters": count_parameters(net),
        "bytes": nbytes,
        "size_mib": nbytes / 2**20,
        "size_mb": nbytes / 1e6,
        "macs": int(macs),
    }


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
    """Median batch-1 latency [ms] of `net` exported to ONNX and run by onnxruntime on the CPU."""
    import time

    import onnxruntime as ort

    x = torch.zeros(1, 1, size, size)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "net.onnx")
        torch.onnx.export(net.eval(), (x,), path, dynamo=True, verbose=False)
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
        feed = {session.get_inputs()[0].name: x.numpy()}
        for _ in range(warmup):
            session.run(None, feed)
        times = []
        for _ in range(runs):
            started = time.perf_counter()
            session.run(None, feed)
            times.append(time.perf_counter() - started)
    return 1000 * float(np.median(times))


def table5(rows: pd.DataFrame) -> pd.DataFrame:
    """The paper's Table 5 per criterion from per-fold rows (columns criterion, fold, stage
    before|after, parameters, size_mib, size_mb, latency_ms, accuracy): mean over folds, the
    relative change (after - before) / before of the first four, and accuracy as a difference
    in points."""
    out = []
    for criterion, part in rows.groupby("criterion", sort=False):
        mean = part.groupby("stage")[
            ["parameters", "size_mib", "size_mb", "latency_ms", "accuracy"]
        ].mean()
        before, after = mean.loc["before"], mean.loc["after"]
        for quantity in ("parameters", "size_mib", "size_mb", "latency_ms"):
            out.append(
                {
                    "criterion": criterion,
                    "quantity": quantity,
                    "before": before[quantity],
                    "after": after[quantity],
                    "change": (after[quantity] - before[quantity]) / before[quantity],
                }
            )
        out.append(
            {
                "criterion": criterion,
                "quantity": "accuracy_pct",
                "before": 100 * before.accuracy,
                "after": 100 * after.accuracy,
                "change": 100 * (after.accuracy - before.accuracy),
            }
        )
    return pd.DataFrame(out)


def table5_markdown(table: pd.DataFrame, header: str) -> str:
    labels = {
        "parameters": "Parameters",
        "size_mib": "Size (MiB, 2^20 B)",
        "size_mb": "Size (MB, 10^6 B)",
        "latency_ms": "Time (ms)",
        "accuracy_pct": "Accuracy (%)",
    }
    lines = ["# Pruning (cf. paper Table 5)", "", header, ""]
    for criterion, part in table.groupby("criterion", sort=False):
        lines += [f"## {criterion}", "", "| | Before | After | Change |", "|---|---|---|---|"]
        for _, r in part.iterrows():
            fmt = (
                "{:,.0f}"
                if r.quantity == "parameters"
                else "{:.2f}"
                if r.quantity != "latency_ms"
                else "{:.3f}"
            )
            change = (
                f"{r.change:+.2f} points"
                if r.quantity == "accuracy_pct"
                else f"{100 * r.change:+.2f} %"
            )
            lines.append(
                f"| {labels[r.quantity]} | {fmt.format(r.before)} | {fmt.format(r.after)} | "
                f"{change} |"
            )
        lines.append("")
    lines += [
        (
            "Change is (After - Before) / Before, except accuracy: the difference in points, as "
            "the paper's "
            "1.53% is. Accuracy is the mean over the folds' test parts; parameters, size and "
            "time are "
            "the mean over the folds' nets (equal within a criterion)."
        ),
        "",
    ]
    return "\n".join(lines)

"""Evaluation of model files on a fold's test part: predictions, accuracy, per-class scores,
confusion matrix and footprint (parameters, file size, MACs); the first conv layer's feature
maps. Latency: aerofdc.nets.latency; Table 5 from these rows: aerofdc.nets.table5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
import torch_pruning as tp
from sklearn.metrics import confusion_matrix, precision_recall_fscore_support
from torch import nn

from aerofdc.data.faults import CLASS_NAMES, N_CLASSES, majority_rate
from aerofdc.nets.model import conv_blocks, count_parameters, features_of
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


def count_macs(net: nn.Module, size: int) -> int:
    """Multiply-accumulates of one forward pass of a size x size image (Torch-Pruning's count),
    in eval mode: a training-mode pass would move BatchNorm's running statistics."""
    was_training = net.training
    net.eval()
    try:
        macs, _ = tp.utils.count_ops_and_params(net, torch.zeros(1, 1, size, size))
    finally:
        net.train(was_training)
    return int(macs)


def footprint(net: nn.Module, path: Path, size: int) -> dict[str, float]:
    """Parameters, file size (bytes, MiB = 2^20 bytes, MB = 10^6 bytes) and MACs at `size`."""
    nbytes = path.stat().st_size
    return {
        "parameters": count_parameters(net),
        "bytes": nbytes,
        "size_mib": nbytes / 2**20,
        "size_mb": nbytes / 1e6,
        "macs": count_macs(net, size),
    }


def net_row(
    name: str,
    net: nn.Module,
    meta: ModelMeta,
    path: Path,
    sdi: np.ndarray,
    labels: np.ndarray,
    size: int,
) -> tuple[dict[str, Any], dict[str, Any], pd.DataFrame]:
    """A net's row of the test part: accuracy, macro-F1 and footprint; its scores; and
    `actual,predicted` class names per window (DVC's confusion template)."""
    predicted = predict(net, meta, sdi).argmax(1)
    s = scores(labels, predicted)
    names = np.asarray(CLASS_NAMES)
    pairs = pd.DataFrame({"actual": names[labels], "predicted": names[predicted]})
    return (
        {
            "net": name,
            "accuracy": s["accuracy"],
            "macro_f1": s["macro_f1"],
            **footprint(net, path, size),
        },
        s,
        pairs,
    )


@torch.inference_mode()
def first_conv_maps(
    net: nn.Module, meta: ModelMeta, sdi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The net's input image of one SDI [S, S] and its first conv layer's feature maps after
    the ReLU [C, S, S] (through the BatchNorm2d in vgg16_bn)."""
    image = net_input(sdi[None], meta)
    features = features_of(net)
    first = list(features).index(conv_blocks(net)[0]) + 1
    return image[0, 0].numpy(), torch.relu(features[:first](image))[0].numpy()

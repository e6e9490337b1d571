"""`aerofdc export`: a model file as an ONNX graph, and the graph back as a detector.

The graph takes what the net takes, the inflated and normalised images [N, 1, S, S] (input
`image`, any N), and gives its logits (`logits`); stacking, inflation and the decision rule stay
in Python, the same code for a model file and a graph (aerofdc.logs.detect). The model file's
metadata (augmentation method, image size, normalisation, class names, decision rule, where it
was trained) rides along as the graph's metadata property `aerofdc`, JSON. With `--int8` a
statically quantised copy is written beside it (ONNX Runtime's quantisation tools, QDQ, int8
weights per channel, the narrow convs kept fp32), its activation ranges calibrated on training
windows of the model's own fold — never its test part.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from aerofdc.artifacts import Artifacts
from aerofdc.errors import InputError
from aerofdc.io import atomic_file
from aerofdc.nets.modelfile import ModelMeta, net_input
from aerofdc.nets.onnxgraph import INPUT, OnnxNet, to_onnx

META_KEY = "aerofdc"  # the metadata property holding ModelMeta as JSON
CALIBRATION_WINDOWS = 256  # training windows the int8 activation ranges are measured on
CALIBRATION_BATCH = 32
# Convs with fewer output channels stay fp32 in the int8 copy: ONNX Runtime's int8 convs
# (QLinearConv, NHWC) lose to its blocked fp32 convs there. The full-width net pruned at 0.898
# (convs of 6, 6, 13, 13, 26, ... channels) ran at 224x224, 1 thread, in 5.1 ms all int8, 2.7 ms
# with its four convs under 16 channels in fp32, against 3.9 ms fp32 (/tmp scratch, one run,
# alternating rounds); keeping 2, 7 or 10 convs fp32 gave 3.0, 3.1, 3.6 ms
INT8_MIN_CHANNELS = 16


def load_onnx_detector(path: Path) -> tuple[nn.Module, ModelMeta]:
    """(net, metadata) of a graph `aerofdc export` wrote; InputError names any other file."""
    if not path.is_file():
        raise InputError(f"{path}: ONNX file not found")
    try:
        net = OnnxNet(path)
    except Exception as err:  # onnxruntime raises its own types for a torn or foreign file
        raise InputError(
            f"{path}: not a readable ONNX graph ({str(err).splitlines()[0]})"
        ) from None
    stored = net.session.get_modelmeta().custom_metadata_map.get(META_KEY)
    if stored is None:
        raise InputError(
            f"{path}: an ONNX graph without aerofdc's metadata; export it with aerofdc export"
        )
    return net, ModelMeta.from_dict(json.loads(stored))


@dataclass(frozen=True)
class Exported:
    fp32: Path
    int8: Path | None
    agreement: float | None  # the share of calibration windows both graphs give one class


def export(
    net: nn.Module, meta: ModelMeta, out: Path, *, int8: bool, data: Path = Path("data")
) -> Exported:
    """Write `net` as `out`/model.onnx (and model.int8.onnx with `int8`), each holding `meta`;
    both are made first, so a failure leaves neither."""
    art = Artifacts(data, Path("models"), Path("reports"))
    images = calibration_images(meta, art) if int8 else None  # bad input before any work
    with tempfile.TemporaryDirectory() as tmp:
        raw = to_onnx(net, net_input(np.zeros((2, 15, 31), dtype=np.float32), meta), Path(tmp))
        fp32, int8_path = out / "model.onnx", out / "model.int8.onnx"
        made = {fp32: raw}
        agreement = None
        if images is not None:
            quantised = quantise(raw, Path(tmp), images)
            made[int8_path] = quantised
            x = torch.from_numpy(images)
            same = OnnxNet(raw)(x).argmax(1) == OnnxNet(quantised)(x).argmax(1)
            agreement = float(same.float().mean())
        for target, source in made.items():
            _save_with_meta(source, target, meta)
    return Exported(fp32, int8_path if int8_path in made else None, agreement)


def fold_windows(
    meta: ModelMeta, art: Artifacts, role: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The SDI store (memory-mapped), its labels, and the sorted indices of the `role` windows
    ("train", "val", "test") of the fold the model was trained on (its metadata names one)."""
    from aerofdc.data.datamodule import read_folds, read_store
    from aerofdc.data.folds import windows

    assert meta.splitter is not None and meta.fold is not None  # the callers say what is missing
    sdi, labels = read_store(art.sdi)
    return sdi, labels, windows(read_folds(art.folds, len(sdi)), meta.splitter, meta.fold, role)


def calibration_images(meta: ModelMeta, art: Artifacts) -> np.ndarray:
    """CALIBRATION_WINDOWS training windows of the model's fold (seeded), as its input images."""
    if meta.splitter is None or meta.fold is None:
        raise InputError(
            "--int8: the model file names no training fold (metadata splitter, fold), so there "
            "are no training windows to calibrate on"
        )
    sdi, _, train = fold_windows(meta, art, "train")
    if not len(train):
        raise InputError(f"{art.folds}: no training windows of {meta.splitter} fold {meta.fold}")
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(train, min(CALIBRATION_WINDOWS, len(train)), replace=False))
    return net_input(np.asarray(sdi[pick]), meta).numpy()


def narrow_convs(graph: Path) -> list[str]:
    """The names of the graph's Conv nodes with fewer than INT8_MIN_CHANNELS output channels."""
    import onnx

    model = onnx.load(str(graph))
    channels = {w.name: w.dims[0] for w in model.graph.initializer}
    return [
        n.name
        for n in model.graph.node
        if n.op_type == "Conv" and channels.get(n.input[1], INT8_MIN_CHANNELS) < INT8_MIN_CHANNELS
    ]


def quantise(raw: Path, tmp: Path, images: np.ndarray) -> Path:
    """`raw` statically quantised (QDQ; int8 weights per channel, uint8 activations whose
    ranges `images` set; convs narrower than INT8_MIN_CHANNELS kept fp32), written in the
    folder `tmp`."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.batches: Iterator[np.ndarray] = iter(
                images[i : i + CALIBRATION_BATCH] for i in range(0, len(images), CALIBRATION_BATCH)
            )

        def get_next(self) -> dict[str, Any] | None:
            batch = next(self.batches, None)
            return None if batch is None else {INPUT: batch}

    prepared, quantised = tmp / "prepared.onnx", tmp / "int8.onnx"
    quant_pre_process(str(raw), str(prepared))
    quantize_static(
        str(prepared),
        str(quantised),
        Reader(),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        weight_type=QuantType.QInt8,
        activation_type=QuantType.QUInt8,
        nodes_to_exclude=narrow_convs(prepared),
    )
    return quantised


def _save_with_meta(source: Path, target: Path, meta: ModelMeta) -> None:
    import onnx

    model = onnx.load(str(source))
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta.to_dict(), sort_keys=True)
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(target) as tmp:
        onnx.save(model, str(tmp))

"""A net as an ONNX graph and the graph run by ONNX Runtime: what `aerofdc export` writes
(aerofdc.deploy.onnxfile adds the model file's metadata and the int8 copy) and what evaluate
times. The graph takes the inflated, normalised images [N, 1, S, S] (input `image`, any N) and
gives the logits (`logits`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

INPUT, OUTPUT = "image", "logits"


class OnnxNet(nn.Module):
    """An exported graph run by ONNX Runtime, called as the torch net is (images -> logits)."""

    def __init__(self, path: Path, threads: int | None = None) -> None:
        super().__init__()
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only: stderr is the one-line answer's
        if threads is not None:  # else ONNX Runtime's default: every core
            options.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        images = np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32)
        return torch.from_numpy(self.session.run([OUTPUT], {INPUT: images})[0])


def to_onnx(net: nn.Module, example: torch.Tensor, folder: Path) -> Path:
    """`net` (in eval mode) exported to `folder`/raw.onnx: input `image` of any batch size, as
    `example` otherwise; output `logits`."""
    program = torch.onnx.export(
        net.eval(),
        (example,),
        dynamo=True,
        verbose=False,
        input_names=[INPUT],
        output_names=[OUTPUT],
        dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=1 << 20)},),
    )
    assert program is not None  # dynamo=True returns the program
    raw = folder / "raw.onnx"
    program.save(str(raw))
    return raw

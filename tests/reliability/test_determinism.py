"""Training twice on CPU with one seed gives identical weights and history: finetune's own code
path (SdiDataModule, FdcModule, make_trainer) on test_learning's synthetic SDI task, at each
thread count a stage may run with.

Where it cannot hold: on a GPU, cuDNN's fastest convolution algorithms and atomic adds make
runs differ in the last bits unless `torch.use_deterministic_algorithms(True)` (slower, and
some ops then raise); on CPU the bits also depend on the thread count (oneDNN splits its
reductions by thread) and on the CPU's instruction set, so a run compares with a run of the
same `runtime.threads` on the same machine, which is what this test holds."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from test_learning import synthetic_store

from aerofdc.config import compose, validate
from aerofdc.data.datamodule import datamodule_for
from aerofdc.nets.model import init_weights, vgg16_fdc_of
from aerofdc.nets.train import FdcModule, make_trainer

pytestmark = pytest.mark.slow  # four short trainings

EPOCHS = 2


def train_once(root) -> tuple[dict[str, torch.Tensor], list[dict[str, float]]]:
    """The smoke net trained EPOCHS epochs on the synthetic store under `root`, as
    tests/test_learning.py trains it: its weights and per-epoch history."""
    cfg = validate(compose("smoke", [f"paths.data={root}", "augment=all_tile"]))
    t = cfg.train
    L.seed_everything(t.seed, verbose=False)
    net = vgg16_fdc_of(cfg.model)
    init_weights(net, cfg.model.weights)
    module = FdcModule(net, t)
    trainer = make_trainer(t, cfg.runtime, EPOCHS, progress=False, root=root.parent)
    trainer.fit(module, datamodule=datamodule_for(cfg, "all_tile", 0))
    return {k: v.clone() for k, v in module.net.state_dict().items()}, module.history


@pytest.mark.parametrize("threads", [1, 2])
def test_training_twice_with_one_seed_gives_identical_weights(tmp_path, threads):
    synthetic_store(tmp_path / "data")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        (first, history1), (second, history2) = (train_once(tmp_path / "data") for _ in range(2))
    finally:
        torch.set_num_threads(before)
    assert first.keys() == second.keys()
    differ = [k for k in first if not torch.equal(first[k], second[k])]
    assert not differ, f"{len(differ)} of {len(first)} tensors differ, first {differ[0]}"
    assert history1 == history2 and len(history1) == EPOCHS

"""Pruning: the paper's Taylor criterion (Eq. 17) against an explicit computation, and the
structured pruning of VGG16-FDC by every criterion."""

from typing import Any

import pytest
import torch
from torch import nn

from aerofdc.nets.model import (
    build_vgg16_fdc,
    classifier_of,
    count_parameters,
    features_of,
    head_of,
    widths_of,
)
from aerofdc.pruning.prune import CRITERIA, ActivationTaylorImportance, importance_for, prune


def eq17_by_retained_gradients(model, batches):
    """|1/M sum_m dC/dz_m z_m| per output channel of every conv and hidden Linear, averaged over
    samples: a forward pass written out layer by layer, keeping each layer's output's gradient.
    In vgg16_bn z is a conv's BatchNorm2d output, scored for the conv it follows."""
    layers = [m for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))][:-1]
    sums, count = {m: torch.zeros(()) for m in layers}, 0
    model.eval()
    for images, labels in batches:
        outputs, x, owner = {}, images, None
        for module in (
            list(model.features) + [model.avgpool, model.flatten] + list(model.classifier)
        ):
            x = nn.functional.relu(x) if isinstance(module, nn.ReLU) else module(x)
            if module in sums:
                owner = module
            if owner is not None and not isinstance(module, (nn.Conv2d, nn.BatchNorm2d, nn.Linear)):
                owner = None  # z of the layer is the tensor before this module
            if owner is not None:
                x.retain_grad()
                outputs[owner] = x
        nn.functional.cross_entropy(x, labels).backward()
        for module, z in outputs.items():
            assert z.grad is not None
            product = z.grad * z
            sums[module] = sums[module] + (
                product.flatten(2).mean(2) if z.dim() == 4 else product
            ).abs().sum(0)
        count += len(labels)
        model.zero_grad()
    return {m: s / count for m, s in sums.items()}


@pytest.mark.parametrize("arch", ["vgg16", "vgg16_bn"])
def test_taylor_scores_are_the_papers_eq17(arch):
    torch.manual_seed(0)
    model = build_vgg16_fdc(width=0.0625, arch=arch)
    if arch == "vgg16_bn":  # running stats away from their init, so BN is not the identity
        model.train()
        with torch.no_grad():
            for _ in range(3):
                model(torch.randn(8, 1, 32, 32) * 3 + 1)
    batches = [(torch.randn(6, 1, 32, 32), torch.randint(0, 10, (6,))) for _ in range(3)]
    importance = ActivationTaylorImportance()
    importance.accumulate(model, batches)
    expected = eq17_by_retained_gradients(model, batches)
    assert len(expected) == 13 + 2
    for module, scores in expected.items():
        torch.testing.assert_close(importance.scores(module), scores, rtol=1e-4, atol=1e-9)
    assert all(m.inplace for m in model.modules() if isinstance(m, nn.ReLU)), (
        "in-place ReLUs restored"
    )


@pytest.mark.parametrize("criterion", CRITERIA)
def test_batch_norm_channels_go_with_their_conv(criterion):
    torch.manual_seed(5)
    model = build_vgg16_fdc(width=0.25, arch="vgg16_bn")
    importance = importance_for(criterion)
    x, y = torch.randn(4, 1, 32, 32), torch.randint(0, 10, (4,))
    if criterion == "taylor":
        importance.accumulate(model, [(x, y)])
    prune(model, importance, 0.5, x[:1])
    layers = list(features_of(model))
    for i, m in enumerate(layers):
        if isinstance(m, nn.Conv2d):
            assert layers[i + 1].num_features == m.out_channels
            assert layers[i + 1].running_mean.shape == (m.out_channels,)
    assert widths_of(model)[0][0] == 8 and model.eval()(x).shape == (4, 10)


def test_taylor_needs_scores_before_pruning():
    model = build_vgg16_fdc(width=0.0625)
    with pytest.raises(RuntimeError, match="accumulate"):
        prune(model, ActivationTaylorImportance(), 0.5, torch.randn(1, 1, 32, 32))


@pytest.mark.parametrize("criterion", CRITERIA)
def test_every_criterion_prunes_every_layer_but_the_head(criterion):
    torch.manual_seed(1)
    model = build_vgg16_fdc(width=0.25)
    importance = importance_for(criterion)
    x, y = torch.randn(4, 1, 32, 32), torch.randint(0, 10, (4,))
    if criterion == "taylor":
        importance.accumulate(model, [(x, y)])
    before = count_parameters(model)
    prune(model, importance, 0.5, x[:1])
    convs, hidden = widths_of(model)
    assert convs == [8, 8, 16, 16, 32, 32, 32, 64, 64, 64, 64, 64, 64] and hidden == [512, 512]
    assert head_of(model).out_features == 10
    assert count_parameters(model) < 0.3 * before
    assert model(x).shape == (4, 10)


def test_l1_keeps_the_filters_of_largest_l1_norm():
    torch.manual_seed(2)
    model = build_vgg16_fdc(width=0.125)
    first = features_of(model)[0]
    assert isinstance(first, nn.Conv2d)
    norms = first.weight.detach().abs().sum(dim=(1, 2, 3))
    with torch.no_grad():
        first.weight[:4] *= 10  # make filters 0..3 the strongest
    kept = first.weight.detach()[:4].clone()
    prune(model, importance_for("l1"), 0.5, torch.randn(1, 1, 32, 32))
    pruned = features_of(model)[0]
    assert isinstance(pruned, nn.Conv2d)
    assert norms.numel() == 8 and pruned.out_channels == 4
    torch.testing.assert_close(pruned.weight.detach(), kept)


def test_zero_gradients_are_an_error():
    model = build_vgg16_fdc(width=0.0625)
    for p in model.parameters():
        nn.init.zeros_(p)  # every activation and gradient is zero
    with pytest.raises(RuntimeError, match="zero"):
        ActivationTaylorImportance().accumulate(
            model, [(torch.randn(2, 1, 32, 32), torch.tensor([0, 1]))]
        )


@pytest.mark.parametrize("arch", ["vgg16", "vgg16_bn"])
def test_a_saved_pruned_net_loads_weights_only_and_gives_identical_outputs(tmp_path, arch):
    from aerofdc.nets.modelfile import ModelMeta, load_model_file, save_model_file

    torch.manual_seed(3)
    model = build_vgg16_fdc(width=0.125, arch=arch, dropout=0.2)
    prune(model, importance_for("l2"), 0.7, torch.zeros(1, 1, 32, 32))
    meta = ModelMeta(
        "all_tile", 32, 0.449, 0.226, criterion="l2", ratio=0.7, persistence={"k": 3, "n": 5}
    )
    save_model_file(tmp_path / "m.pt", model, meta)
    raw = torch.load(tmp_path / "m.pt", weights_only=True)
    assert raw["conv_widths"] == widths_of(model)[0]
    loaded, loaded_meta = load_model_file(tmp_path / "m.pt")
    x = torch.randn(3, 1, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded(x), model.eval()(x))
    assert (
        loaded_meta == meta
    )  # the typed metadata round-trips through the plain dict the file stores
    assert classifier_of(loaded)[2].p == 0.2


@pytest.mark.parametrize("arch", ["vgg16", "vgg16_bn"])
def test_onnx_export_matches_torch(tmp_path, arch):
    import onnxruntime as ort

    torch.manual_seed(4)
    model = build_vgg16_fdc(width=0.125, arch=arch)
    prune(model, importance_for("l1"), 0.9, torch.zeros(1, 1, 32, 32))
    model.eval()
    x = torch.randn(1, 1, 32, 32)
    torch.onnx.export(model, (x,), tmp_path / "m.onnx", dynamo=True, verbose=False)
    session = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    (out,) = session.run(None, {session.get_inputs()[0].name: x.numpy()})
    with torch.no_grad():
        torch.testing.assert_close(torch.from_numpy(out), model(x), rtol=1e-4, atol=1e-4)


def test_every_pruned_layer_keeps_min_channels():
    # At ratio 0.9 a 1/8-width net's 16-channel convs would keep 1 channel: a bottleneck.
    model = build_vgg16_fdc(width=0.125, arch="vgg16_bn")
    prune(model, importance_for("l1"), 0.9, torch.zeros(1, 1, 32, 32), min_channels=4)
    convs, hidden = widths_of(model)
    assert min(convs) == 4 and convs[-1] == 6 and hidden == [51, 51]  # 64 and 512 lose 90 %
    assert model.eval()(torch.zeros(2, 1, 32, 32)).shape == (2, 10)


def test_the_classifier_ratio_prunes_the_hidden_linears_apart_from_the_convs():
    # at 32x32 the first hidden Linear reads the last conv's 1x1 map copied 7x7 times: at one
    # ratio of 0.9 it holds most of what is left; 0.96 there buys convs of twice the width
    uniform = build_vgg16_fdc(width=0.125, arch="vgg16_bn")
    prune(uniform, importance_for("l1"), 0.9, torch.zeros(1, 1, 32, 32), min_channels=4)
    split = build_vgg16_fdc(width=0.125, arch="vgg16_bn")
    prune(split, importance_for("l1"), 0.8, torch.zeros(1, 1, 32, 32), 4, classifier_ratio=0.96)
    convs, hidden = widths_of(split)
    assert convs[-1] == 12 and hidden == [20, 20]  # 64 lose 80 %, 512 lose 96 %
    assert abs(count_parameters(split) - count_parameters(uniform)) < 100  # the same budget
    first = classifier_of(uniform)[0]
    assert isinstance(first, nn.Linear)
    assert first.weight.numel() > count_parameters(uniform) / 2  # where a uniform ratio spends it
    with pytest.raises(ValueError, match="classifier ratio"):
        prune(split, importance_for("l1"), 0.5, torch.zeros(1, 1, 32, 32), classifier_ratio=1.0)


def test_a_model_files_bytes_depend_on_the_net_and_its_metadata_only(tmp_path):
    """Not on the file's name or the process that wrote it: torch, given a path, names the
    archive's records after the (temporary) file, so reruns wrote different bytes (and sizes)."""
    from aerofdc.nets.modelfile import ModelMeta, save_model_file

    model = build_vgg16_fdc(width=0.0625)
    meta = ModelMeta("all_tile", 32, 0.449, 0.226)
    save_model_file(tmp_path / "a.pt", model, meta)
    save_model_file(tmp_path / "another" / "fold0.pt", model, meta)
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "another" / "fold0.pt").read_bytes()


def test_distillation_adds_the_teachers_softened_answers_to_the_loss():
    from aerofdc.config import Train
    from aerofdc.pruning.retrain import DistilledModule

    torch.manual_seed(0)
    net, teacher = nn.Linear(6, 10), nn.Sequential(nn.Linear(6, 10), nn.BatchNorm1d(10))
    images, labels = torch.randn(8, 6), torch.randint(0, 10, (8,))
    module = DistilledModule(net, Train(), teacher, weight=0.75, t=4.0)
    logits = net(images)
    loss = module.training_loss(images, logits, labels)
    ce = nn.functional.cross_entropy(logits, labels)
    p_teacher = torch.softmax(teacher.eval()(images) / 4, 1)
    kl = (p_teacher * (p_teacher.log() - torch.log_softmax(logits / 4, 1))).sum(1).mean()
    assert loss.item() == pytest.approx((0.25 * ce + 0.75 * 16 * kl).item(), rel=1e-5)
    # each image's answer is computed once, and a batch mixing known and new images gets both
    mixed = torch.cat([images[:3], torch.randn(2, 6)])
    expected = teacher(mixed)
    assert len(module.taught) == 8 and torch.allclose(module.teacher_logits(mixed), expected)
    assert len(module.taught) == 10
    loss.backward()
    assert net.weight.grad is not None and all(p.grad is None for p in teacher.parameters())
    assert not teacher.training  # BatchNorm's running statistics, never the batch's
    module.train()
    module.on_train_epoch_start()
    assert not teacher.training
    # at weight 0 it is plain cross-entropy
    plain = DistilledModule(net, Train(), teacher, weight=0.0, t=4.0)
    assert plain.training_loss(images, logits, labels).item() == pytest.approx(ce.item())


@pytest.mark.parametrize(
    ("setting", "weight", "taught", "schedule", "stop"),
    [
        ("tune.distill=false tune.prefix=false", 0.9, False, 3, None),
        ("tune.distill=true tune.prefix=false", 0.9, True, 3, None),
        ("tune.distill=true tune.prefix=false", 0.0, False, 3, None),
        # the start of prune's re-training: its 5 epochs' schedule, stopped after the trial's 3
        ("tune.prefix=true", 0.9, True, 5, 3),
        ("tune.prefix=true", 0.0, False, 5, 3),
    ],
)
def test_a_trial_distils_the_parent_only_with_tune_distill_or_prefix(
    tmp_path, monkeypatch, setting, weight, taught, schedule, stop
):
    from aerofdc.config import compose, validate
    from aerofdc.nets.modelfile import ModelMeta, save_model_file
    from aerofdc.pruning import retrain

    overrides = [
        *setting.split(),
        f"prune.distill_weight={weight}",
        "tune.epochs=3",
        "prune.epochs=5",
    ]
    cfg = validate(compose("smoke", overrides))
    parent = tmp_path / "parent.pt"
    save_model_file(parent, build_vgg16_fdc(width=0.0625), ModelMeta("all_tile", 32, 0.4, 0.2))
    seen: dict[str, Any] = {}

    def finetune_pruned(cfg, net, datamodule, epochs, teacher=None, stop_after=None):
        seen.update(epochs=epochs, teacher=teacher, stop_after=stop_after)
        return [{"val_acc": 0.5}]

    monkeypatch.setattr(retrain, "finetune_pruned", finetune_pruned)
    no_data: Any = None  # finetune_pruned, replaced, reads none
    assert retrain.trial_finetune(cfg, nn.Linear(2, 2), no_data, parent) == [{"val_acc": 0.5}]
    assert seen["epochs"] == schedule and seen["stop_after"] == stop
    assert isinstance(seen["teacher"], retrain.Teacher) == taught


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["tune.train_fraction=0.5"], "tune.train_fraction"),
        (["tune.distill=true"], "tune.distill"),
        (["tune.epochs=6"], "tune.epochs"),
    ],
)
def test_a_prefix_trial_refuses_settings_that_are_not_the_full_retrainings(overrides, key):
    from aerofdc.config import compose, validate
    from aerofdc.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"^{key}: "):
        validate(compose("smoke", ["tune.prefix=true", "prune.epochs=5", *overrides]))


@pytest.mark.parametrize(("patience", "stop_after"), [(None, None), (3, None), (3, 2), (None, 2)])
def test_a_retraining_stops_early_with_prune_patience_and_a_trial_after_its_epochs(
    monkeypatch, patience, stop_after
):
    from lightning.pytorch.callbacks import EarlyStopping

    from aerofdc.config import compose, validate
    from aerofdc.pruning import retrain

    setting = "null" if patience is None else patience
    cfg = validate(compose("smoke", [f"prune.patience={setting}"]))
    seen: dict[str, Any] = {}

    def fit(module, datamodule, runtime, epochs, callbacks=(), progress=True):
        seen.update(epochs=epochs, callbacks=list(callbacks))
        return module

    monkeypatch.setattr(retrain, "fit", fit)
    no_data: Any = None  # fit, replaced, reads none
    retrain.finetune_pruned(cfg, nn.Linear(2, 2), no_data, 7, stop_after=stop_after)
    early = [c for c in seen["callbacks"] if isinstance(c, EarlyStopping)]
    cut = [c.epochs for c in seen["callbacks"] if isinstance(c, retrain.StopAfter)]
    assert seen["epochs"] == 7 and cut == ([] if stop_after is None else [stop_after])
    # a trial is the start of the schedule, cut by its epochs alone
    assert len(early) == (patience is not None and stop_after is None)
    assert all(c.patience == patience and c.monitor == "val_acc" for c in early)


def test_the_budget_net_is_the_most_accurate_or_the_largest_trial_inside_the_budget():
    import pandas as pd

    from aerofdc.pruning.study import budget_trial

    table = pd.DataFrame(
        {
            "trial": [0, 1, 2, 3, 4],
            "parameters": [21_000, 12_000, 9_000, 40_000, 21_000],
            "val_acc": [0.48, 0.49, 0.49, 0.70, 0.48],
            "within_budget": [True, True, True, False, True],
            "same_net_as": [pd.NA, pd.NA, pd.NA, pd.NA, 0],
        }
    )
    accurate, largest = budget_trial(table, "accurate"), budget_trial(table, "largest")
    assert accurate is not None and accurate.trial == 2  # 0.49, then the smaller
    assert largest is not None and largest.trial == 0  # not 3 (over the budget), 4 (a repeat)
    assert budget_trial(table[table.trial == 3], "largest") is None

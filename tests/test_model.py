"""VGG16-FDC: size, forward shape and the ImageNet / random / auto weight sources, offline."""

from __future__ import annotations

import logging
import urllib.error

import pytest
import torch
import torchvision

from aerofdc.nets.model import (
    WeightsUnavailable,
    build_vgg16_fdc,
    count_parameters,
    imagenet_cache_path,
    init_weights,
    load_imagenet_weights,
)


@pytest.fixture(scope="module")
def full_net():
    """One width-1.0 net (134 M parameters, 537 MB) shared by the tests below, to save time."""
    return build_vgg16_fdc()


@pytest.fixture
def hub_dir(tmp_path, monkeypatch):
    """An empty torch hub dir under tmp_path, with downloads failing as they do offline.

    torch.hub.set_dir has no undo, so the module global it sets is monkeypatched instead;
    the failing download keeps the tests hermetic on a machine that is online.
    """
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setattr(torch.hub, "_hub_dir", None)

    def offline(url, *args, **kwargs):
        raise urllib.error.URLError("offline in tests")

    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    return tmp_path / "hub"


def test_full_width_has_the_papers_parameter_count(full_net):
    assert count_parameters(full_net) == 134_300_362


def test_narrow_net_runs_and_is_smaller():
    net = build_vgg16_fdc(width=0.25)
    assert net(torch.randn(2, 1, 64, 64)).shape == (2, 10)
    assert count_parameters(net) < count_parameters(build_vgg16_fdc(width=0.5)) < 134_300_362


def test_imagenet_weights_load_from_the_hub_cache(full_net, hub_dir):
    torch.manual_seed(0)
    saved = torchvision.models.vgg16().state_dict()  # torchvision's names and shapes
    path = hub_dir / "checkpoints" / "vgg16-397923af.pth"  # the name the weights' URL gives
    assert imagenet_cache_path() == path
    path.parent.mkdir(parents=True)
    torch.save(saved, path)

    assert init_weights(full_net, "imagenet") == "imagenet"
    own = full_net.state_dict()
    torch.testing.assert_close(
        own["features.0.weight"], saved["features.0.weight"].sum(dim=1, keepdim=True)
    )
    torch.testing.assert_close(own["features.14.weight"], saved["features.14.weight"])
    assert own["classifier.6.weight"].shape == (10, 4096)  # fresh head, not the 1000-class one


def test_batch_norm_layout_matches_torchvision_vgg16_bn():
    """vgg16_bn has torchvision's state-dict names (its ImageNet file loads by name), and
    imagenet_cache_path names that file."""
    ours = build_vgg16_fdc(width=1.0, arch="vgg16_bn")
    theirs = torchvision.models.vgg16_bn().state_dict()
    assert [k for k in ours.state_dict() if k != "features.0.weight"] == [
        k for k in theirs if k != "features.0.weight"
    ]
    assert count_parameters(ours) == 134_308_810
    assert imagenet_cache_path("vgg16_bn").name == "vgg16_bn-6c64b313.pth"


def test_imagenet_weights_load_for_vgg16_bn(hub_dir):
    torch.manual_seed(0)
    saved = torchvision.models.vgg16_bn().state_dict()
    # torchvision's file predates BN's num_batches_tracked counters
    saved = {k: v for k, v in saved.items() if not k.endswith("num_batches_tracked")}
    path = imagenet_cache_path("vgg16_bn")
    path.parent.mkdir(parents=True)
    torch.save(saved, path)
    net = build_vgg16_fdc(arch="vgg16_bn")
    assert init_weights(net, "imagenet") == "imagenet"
    own = net.state_dict()
    torch.testing.assert_close(own["features.1.running_var"], saved["features.1.running_var"])
    torch.testing.assert_close(
        own["features.0.weight"], saved["features.0.weight"].sum(dim=1, keepdim=True)
    )


def test_unknown_arch_is_refused():
    with pytest.raises(ValueError, match="model.arch"):
        build_vgg16_fdc(width=0.25, arch="resnet")


def test_imagenet_needs_full_width():
    with pytest.raises(ValueError, match="width=1.0"):
        load_imagenet_weights(build_vgg16_fdc(width=0.25))


def test_imagenet_without_the_file_raises_one_line(full_net, hub_dir):
    with pytest.raises(WeightsUnavailable) as err:
        init_weights(full_net, "imagenet")
    message = str(err.value)
    assert "\n" not in message
    assert str(hub_dir / "checkpoints" / "vgg16-397923af.pth") in message
    assert "model.weights: auto" in message


def test_auto_without_the_file_falls_back_to_random(full_net, hub_dir, caplog):
    with caplog.at_level(logging.WARNING, logger="aerofdc.nets.model"):
        assert init_weights(full_net, "auto") == "random"
    assert "could not be loaded" in caplog.text


def test_random_and_unknown_sources(full_net):
    assert init_weights(full_net, "random") == "random"
    with pytest.raises(ValueError, match="imagenet"):
        init_weights(full_net, "bogus")

"""Grad-CAM: the scores on a hand-built net that looks at one known region, the maps against
Grad-CAM by hand, the back-projection, and the gradcam stage on the smoke profile."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import copy_run, mlflow_runs, run_pipeline_script
from pytorch_grad_cam.utils.image import scale_cam_image
from torch import nn

from aerofdc.config import ConfigError, compose, validate
from aerofdc.data.augment import index_map, to_images
from aerofdc.explain.gradcam import (
    back_project,
    check_gradcam,
    conv_layers,
    layer_cams,
    pointing_hit,
    region_image,
    relevance_mass,
    resolving_layer,
)
from aerofdc.nets.model import build_from_widths, build_vgg16_fdc, classifier_of

LAYERS = [1, 2, 6, 10, 13]


def bright_region_net() -> nn.Module:
    """A VGG16-FDC, one channel wide, whose every conv passes its input through (centre tap 1)
    and whose fault scores sum the last conv's output: its decision rests on the bright pixels."""
    net = build_from_widths([1] * 13, [1, 1], 10)
    with torch.no_grad():
        for conv in conv_layers(net, list(range(1, 14))):
            # no batch norm: each layer is its conv
            assert isinstance(conv, nn.Conv2d) and conv.bias is not None
            conv.weight.zero_()
            conv.weight[0, 0, 1, 1] = 1.0
            conv.bias.zero_()
        linears = [m for m in classifier_of(net) if isinstance(m, nn.Linear)]
        for lin in linears:
            lin.weight.fill_(1.0)
            lin.bias.zero_()
        linears[-1].weight[0] = -1.0  # "no fault" falls as the region brightens
    return net.eval()


def windows_with_bright_regions(n=40, seed=0):
    """SDIs of faint noise with one bright 3-row x 10-column block each, at random places."""
    rng = np.random.default_rng(seed)
    sdi = rng.uniform(0, 0.01, (n, 15, 31)).astype(np.float32)
    regions = np.zeros((n, 15, 31), dtype=bool)
    for i in range(n):
        r, c = rng.integers(0, 13), rng.integers(0, 22)
        regions[i, r : r + 3, c : c + 10] = True
    sdi[regions] = 1.0
    return sdi, regions


@pytest.fixture(scope="module")
def hand_cams():
    sdi, regions = windows_with_bright_regions()
    index = index_map("all_repeat", 64)
    images = to_images(torch.from_numpy(sdi), torch.from_numpy(index), 0.0, 1.0)
    cams = layer_cams(bright_region_net(), images, np.full(len(sdi), 4), LAYERS)
    return cams, np.stack([region_image(r, index) for r in regions])


def test_only_full_resolution_layers_resolve_a_sensor_row():
    assert resolving_layer([1, 2, 6, 10, 13]) == 2
    assert resolving_layer([1, 6]) == 1 and resolving_layer([6, 10, 13]) is None


def test_cams_of_a_net_that_looks_at_the_region_score_high(hand_cams):
    cams, regions = hand_cams
    uniform = regions.mean()
    for li, layer in enumerate(LAYERS):
        mass = np.mean([relevance_mass(c, r) for c, r in zip(cams[li], regions, strict=True)])
        hits = np.mean([pointing_hit(c, r) for c, r in zip(cams[li], regions, strict=True)])
        assert mass > 3 * uniform, (
            f"layer {layer}: relevance mass {mass:.3f} vs uniform {uniform:.3f}"
        )
        assert hits > 0.3, f"layer {layer}: pointing {hits:.3f}"
    first = [relevance_mass(c, r) for c, r in zip(cams[0], regions, strict=True)]
    assert np.mean(first) > 0.8
    assert np.mean([pointing_hit(c, r) for c, r in zip(cams[0], regions, strict=True)]) == 1.0


def test_against_a_shuffled_target_the_score_falls_to_the_uniform_share(hand_cams):
    cams, regions = hand_cams
    shuffled = np.roll(regions, 1, axis=0)  # each map scored against another window's region
    for li, layer in enumerate(LAYERS):
        mass = np.mean([relevance_mass(c, r) for c, r in zip(cams[li], shuffled, strict=True)])
        assert abs(mass - shuffled.mean()) < 0.05, (
            f"layer {layer}: {mass:.3f} vs uniform {shuffled.mean():.3f}"
        )


def test_uniform_map_scores_the_area_share_on_both_measures():
    region = np.zeros((32, 32), dtype=bool)
    region[4:8, 10:20] = True
    cam = np.ones((32, 32), dtype=np.float32)
    assert relevance_mass(cam, region) == pytest.approx(region.mean())
    assert pointing_hit(cam, region) == pytest.approx(region.mean())
    assert np.isnan(relevance_mass(np.zeros_like(cam), region))
    assert np.isnan(pointing_hit(np.zeros_like(cam), region))


@pytest.mark.parametrize(
    "method,size", [("all_tile", 32), ("all_repeat", 64), ("ud_flip_repeat", 224)]
)
def test_back_projection_preserves_mass_and_the_region_share(method, size):
    rng = np.random.default_rng(1)
    index = index_map(method, size)
    cam = rng.random((size, size)).astype(np.float32)
    region = np.zeros((15, 31), dtype=bool)
    region[2, 5:20] = True
    grid, padding = back_project(cam, index)
    assert grid.shape == (15, 31)
    assert grid.sum() + padding == pytest.approx(float(cam.sum(dtype=np.float64)), rel=1e-9)
    assert grid[region].sum() / cam.sum() == pytest.approx(
        relevance_mass(cam, region_image(region, index)), rel=1e-6
    )


def test_layer_cams_equal_grad_cam_by_hand_and_leave_the_net_alone():
    torch.manual_seed(0)
    net = build_vgg16_fdc(width=1 / 16).eval()
    images = torch.randn(3, 1, 32, 32)
    classes = np.array([1, 4, 7])
    got = layer_cams(net, images, classes, [6])[0]
    assert all(
        m.inplace for m in net.modules() if isinstance(m, nn.ReLU)
    )  # the copy was changed, not the net
    # Grad-CAM by hand (paper Eqs. 18-19): alpha_k = mean of d y_c / d A_k, ReLU(sum_k alpha_k A_k)
    plain = build_vgg16_fdc(width=1 / 16)
    plain.load_state_dict(net.state_dict())
    for m in plain.modules():
        if isinstance(m, nn.ReLU):
            m.inplace = False
    acts: dict[str, torch.Tensor] = {}
    conv_layers(plain, [6])[0].register_forward_hook(
        lambda mod, inp, out: acts.setdefault("a", out)
    )
    out = plain.eval()(images)
    a = acts["a"]
    grads = torch.autograd.grad(out[torch.arange(3), torch.from_numpy(classes)].sum(), a)[0]
    cam = torch.relu((grads.mean(dim=(2, 3), keepdim=True) * a).sum(1)).detach().numpy()
    # pytorch_grad_cam min-max scales, resizes bilinearly, then min-max scales again
    assert np.allclose(got, scale_cam_image(scale_cam_image(cam, (32, 32))), atol=1e-5)


def test_the_module_that_builds_the_maps_checks_their_settings():
    for override, key in (
        ("gradcam.method=scorecam", "gradcam.method"),
        ("gradcam.target=other", "gradcam.target"),
        ("gradcam.layers=[1,14]", "gradcam.layers"),
        ("gradcam.windows_per_class=0", "gradcam.windows_per_class"),
    ):
        with pytest.raises(ConfigError, match=key):
            check_gradcam(validate(compose("smoke", [override])))
    check_gradcam(validate(compose("smoke", ["gradcam.method=gradcam++", "gradcam.layers=[13]"])))


@pytest.fixture(scope="module")
def explained(dvc_repo):
    """The smoke pipeline after gradcam (dvc_repo ran every stage)."""
    return dvc_repo


def test_gradcam_stage_writes_scores_figures_and_metrics(explained):
    reports = explained / "reports"
    scores = pd.read_csv(reports / "gradcam_scores.csv")
    assert set(scores.net) == {"unpruned", "pruned"} and set(scores.layer) == set(LAYERS)
    overall = scores[scores["class"] == "all faults"]
    assert len(overall) == 2 * len(LAYERS) and (overall.windows > 0).all()
    assert ((overall.uniform > 0) & (overall.uniform < 1)).all()
    metrics = json.loads((reports / "gradcam_metrics.json").read_text())
    assert metrics["layer"] == 13 and {"relevance_mass", "pointing", "uniform"} <= set(
        metrics["pruned"]
    )
    for net in ("unpruned", "pruned"):  # the metrics are the table's rows of that layer
        row = overall[(overall.net == net) & (overall.layer == metrics["layer"])].iloc[0]
        m = metrics[net]
        assert (m["windows"], m["empty_maps"]) == (row.windows, row.empty_maps), net
        for key in ("relevance_mass", "pointing", "uniform"):  # None in JSON where NaN
            value = float("nan") if m[key] is None else m[key]
            assert value == pytest.approx(row[key], abs=1e-4, nan_ok=True), (net, key)
    assert metrics["resolving"]["layer"] == 2 and "relevance_mass" in metrics["resolving"]["pruned"]
    sensors = pd.read_csv(reports / "gradcam_sensors.csv")
    assert {"V", "alpha", "beta", "z"} <= set(sensors.columns)
    figures = sorted((reports / "gradcam").glob("*.png"))
    assert "relevance.png" in {f.name for f in figures} and len(figures) >= 2
    assert all(f.stat().st_size > 10_000 for f in figures)
    assert "| layer | net |" in (reports / "gradcam_scores.md").read_text()
    run = mlflow_runs(explained, "tags.stage = 'gradcam'")[0]
    assert "unpruned.relevance_mass" in run.data.metrics or "unpruned.uniform" in run.data.metrics


def test_gradcam_plus_plus_and_predicted_targets_run(explained, tmp_path):
    work = copy_run(explained, tmp_path)
    done = run_pipeline_script(
        "gradcam",
        "gradcam.method=gradcam++",
        "gradcam.target=predicted",
        "gradcam.layers=[13]",
        "gradcam.windows_per_class=1",
        cwd=work,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    scores = pd.read_csv(work / "reports" / "gradcam_scores.csv")
    assert set(scores.layer) == {13}


def test_gradcam_without_evaluate_names_the_missing_file(smoke_trained, tmp_path):
    work = copy_run(smoke_trained, tmp_path)
    done = run_pipeline_script("gradcam", cwd=work)
    assert done.returncode == 2
    assert "best_model.json: missing; run the evaluate stage first" in done.stderr
    assert not (work / "reports" / "gradcam_scores.csv").exists()


def test_the_per_class_table_names_each_class_whatever_the_column_order():
    from aerofdc.explain.relevance import ALL
    from aerofdc.report.gradcam import markdown

    row = {
        "net": "pruned",
        "layer": 2,
        "windows": 3,
        "relevance_mass": 0.5,
        "uniform": 0.25,
        "pointing": 0.5,
        "sensor_mass": 0.5,
        "sensor_uniform": 0.1,
        "empty_maps": 0,
        "output_spread": 1.0,
    }
    summary = pd.DataFrame([{**row, "class": ALL}, {**row, "class": "alpha drift"}])  # "class" last
    text = markdown(summary, "header.", last=2, resolving=2)
    assert "| alpha drift | pruned | 3 |" in text

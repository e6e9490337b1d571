"""The seven inflation maps against a direct numpy construction from the paper's equations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aerofdc.data.augment import METHODS, Layout, index_map, inflate, inflate_numpy


def _alternate(first: np.ndarray, second: np.ndarray, count: int, axis: int) -> np.ndarray:
    return np.concatenate([first if k % 2 == 0 else second for k in range(count)], axis=axis)


def paper_construction(M: np.ndarray, method: str, a: int, b: int) -> np.ndarray:
    """The duplicated image M_dup (before padding), written from Eqs. 5-12 directly."""
    lr, ud = M[:, ::-1], M[::-1, :]  # M P_lr and P_ud M
    if method == "all_tile":
        return np.tile(M, (a, b))
    if method == "all_repeat":
        return np.kron(M, np.ones((a, b)))
    if method == "all_flip":
        Mi = _alternate(M, lr, b, axis=1)
        return _alternate(Mi, Mi[::-1, :], a, axis=0)
    if method == "lr_flip_tile":
        return np.tile(_alternate(M, lr, b, axis=1), (a, 1))
    if method == "lr_flip_repeat":
        return np.repeat(_alternate(M, lr, b, axis=1), a, axis=0)
    if method == "ud_flip_tile":
        return np.tile(_alternate(M, ud, a, axis=0), (1, b))
    if method == "ud_flip_repeat":
        return np.repeat(_alternate(M, ud, a, axis=0), b, axis=1)
    raise AssertionError(method)


def test_224_layout_is_the_papers():
    lay = Layout.for_size(224)
    assert (lay.a, lay.b) == (14, 7)
    assert (lay.top, 224 - lay.top - 15 * 14) == (7, 7)
    assert (lay.left, 224 - lay.left - 31 * 7) == (3, 4)


@pytest.mark.parametrize("size", [224, 112, 64, 32])
@pytest.mark.parametrize("method", list(METHODS))
def test_map_matches_the_equations(method, size):
    rng = np.random.default_rng(0)
    sdi = rng.random((3, 15, 31)).astype(np.float32)
    lay = Layout.for_size(size)
    image = inflate_numpy(sdi, index_map(method, size))
    for k in range(len(sdi)):
        dup = paper_construction(sdi[k], method, lay.a, lay.b)
        bottom, right = size - lay.top - dup.shape[0], size - lay.left - dup.shape[1]
        assert bottom - lay.top in (0, 1) and right - lay.left in (0, 1)  # smaller half first
        expected = np.pad(dup, ((lay.top, bottom), (lay.left, right)))
        np.testing.assert_array_equal(image[k], expected)


@pytest.mark.parametrize("method", list(METHODS))
def test_every_sdi_pixel_is_copied_a_times_b(method):
    counts = np.bincount(index_map(method, 224).ravel(), minlength=15 * 31 + 1)
    assert (counts[:-1] == 14 * 7).all()
    assert counts[-1] == 224 * 224 - 210 * 217


def test_methods_differ():
    maps = [index_map(m, 224).tobytes() for m in METHODS]
    assert len(set(maps)) == len(METHODS)


def test_torch_gather_equals_numpy_on_a_batch():
    sdi = torch.rand(5, 15, 31)
    index = torch.from_numpy(index_map("all_flip", 64))
    out = inflate(sdi, index)
    assert out.shape == (5, 1, 64, 64)
    np.testing.assert_array_equal(out[:, 0].numpy(), inflate_numpy(sdi.numpy(), index.numpy()))


def test_bad_method_and_size_are_refused():
    with pytest.raises(ValueError, match="unknown augmentation method 'all_tiles'"):
        index_map("all_tiles")
    with pytest.raises(ValueError, match="smaller than the 15x31 SDI"):
        index_map("all_tile", 20)


def test_augment_stage_writes_maps_previews_and_checks(smoke_run):
    import json

    for method in METHODS:
        saved = np.load(smoke_run / "data" / "augment" / f"{method}.npy")
        np.testing.assert_array_equal(saved, index_map(method, 32))  # smoke profile: 32x32
        check = json.loads((smoke_run / "reports" / "augment" / f"{method}.json").read_text())
        assert check["every_cell_copied_a_times_b"] and check["torch_equals_numpy"]
        assert (smoke_run / "reports" / "augment" / f"{method}.png").stat().st_size > 5_000

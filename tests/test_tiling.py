"""Make-tileable: the wrap seam becomes as continuous as an interior line."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from furao import HeightMap
from furao.samples import fur
from furao.tiling import make_tileable, seam_difference
from furao.validation import FuraoError


@functools.lru_cache(maxsize=1)
def _fur() -> np.ndarray:
    return fur(160, 0).image.astype(np.float64)


def _photo(seed: int, size: int = 120) -> np.ndarray:
    """A non-tileable 'photo': a random crop of the fur under a lighting falloff."""
    source = _fur()
    y0, x0 = np.random.default_rng(seed).integers(0, 160 - size, 2)
    crop = source[y0:y0 + size, x0:x0 + size]
    yy, xx = np.mgrid[0:size, 0:size] / size
    lit = crop * ((0.6 + 0.4 * xx) * (0.7 + 0.3 * yy))[..., None]
    return np.clip(np.rint(lit), 0, 255).astype(np.uint8)


def _line_differences(image: np.ndarray, axis: int) -> np.ndarray:
    """Mean |difference| of every interior pair of neighbouring columns (axis 1) or rows."""
    d = np.abs(np.diff(image.astype(np.float64), axis=axis))
    return d.mean(axis=(0, 2) if axis == 1 else (1, 2))


def test_wrap_seams_become_as_small_as_interior_lines() -> None:
    ratios = []
    for seed in range(6):
        photo = _photo(seed)
        before = seam_difference(photo)
        assert before["seam_x"] > 2 * before["interior_x"]  # the photo really has seams
        tiled = make_tileable(photo)
        after = seam_difference(tiled)
        for axis, key in ((1, "seam_x"), (0, "seam_y")):
            # the seam is no larger than an interior line of the same image …
            assert after[key] <= _line_differences(tiled, axis).max()
        ratios.append((after["seam_x"] / after["interior_x"],
                       after["seam_y"] / after["interior_y"]))
    # … and, over images, no larger than the typical (median) interior line
    assert np.mean(ratios, axis=0).max() < 1.15


def test_the_middle_of_the_photo_is_untouched_and_dtype_kept() -> None:
    photo = _photo(1)
    tiled = make_tileable(photo, feather=0.5)
    assert tiled.dtype == np.uint8 and tiled.shape == photo.shape
    band = 120 // 4  # feather 0.5: a quarter tile on each side of each seam
    inner = slice(band, 120 - band)
    np.testing.assert_array_equal(tiled[inner, inner], photo[inner, inner])
    assert not np.array_equal(tiled, photo)


def test_contrast_is_kept_in_the_blend_band() -> None:
    photo = _photo(2).astype(np.float64) / 255.0
    tiled = make_tileable(photo)
    rows = slice(30, 90)  # rows outside the row blend: only the column blend acts here
    mid = slice(13, 18)  # columns where the weight of the photo is about 0.5
    reference = photo[rows].std()
    assert abs(tiled[rows, mid].std() / reference - 1.0) < 0.15
    plain = 0.5 * photo[rows, mid] + 0.5 * np.roll(photo, -60, axis=1)[rows, mid]
    assert plain.std() / reference < 0.8  # what a plain linear blend would leave


def test_constant_and_tiny_images() -> None:
    flat = np.full((9, 7, 3), 0.25)
    np.testing.assert_allclose(make_tileable(flat), flat)
    assert make_tileable(np.full((1, 1), 0.5)).shape == (1, 1)
    grey = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    assert make_tileable(grey).shape == (3, 4) and make_tileable(grey).dtype == np.uint16


def test_bad_feather_is_an_error() -> None:
    with pytest.raises(FuraoError, match="feather"):
        make_tileable(np.zeros((4, 4)), feather=0.0)


def test_heightmap_make_tileable_wraps() -> None:
    hm = HeightMap.from_array(_photo(3), edge="clamp").make_tileable()
    assert hm.edge == "wrap"
    after = seam_difference(hm.image)
    assert after["seam_x"] < 2 * after["interior_x"]


def test_cli_make_tileable_bakes_a_tileable_height(tmp_path: Path) -> None:
    from furao.cli import main
    from furao.io import read_image, write_png

    write_png(tmp_path / "photo.png", _photo(4))
    for flag, name in (([], "plain"), (["--make-tileable"], "tiled")):
        assert main(["render", str(tmp_path / "photo.png"), "-o", str(tmp_path / name),
                     "--backend", "numpy", "--outputs", "height", *flag]) == 0
    plain = seam_difference(read_image(tmp_path / "plain" / "height.png"))
    tiled = seam_difference(read_image(tmp_path / "tiled" / "height.png"))
    assert plain["seam_x"] > 2 * plain["interior_x"]
    assert tiled["seam_x"] < 1.5 * tiled["interior_x"]
    assert tiled["seam_y"] < 1.5 * tiled["interior_y"]

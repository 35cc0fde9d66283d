"""The kernel variants of this folder against the NumPy float64 reference, on "warp:cpu".

Not in the default suite: ``pytest benchmarks/experiments`` (with ``PYTHONPATH=src``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

wp = pytest.importorskip("warp")
sys.path.insert(0, str(Path(__file__).parent))

import launch  # noqa: E402

from furao import Camera, SSAOParams, backends  # noqa: E402
from furao.sampling import samples_for  # noqa: E402


@pytest.fixture(scope="module")
def wb() -> backends.Backend:
    return backends.get("warp:cpu")


@pytest.fixture(scope="module")
def ref() -> backends.Backend:
    return backends.get("numpy", "float64")


def _surface(ref: backends.Backend) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    height = ref.blur(rng.random((41, 75)), 1.2, "wrap")
    height = (height - height.min()) / (height.max() - height.min())
    return ref.texture_surface(height, 14.0, "clamp")


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_word_and_sixteen_pixel_colour_kernels(wb, ref, channels: int) -> None:
    image = np.random.default_rng(channels).integers(0, 256, (32, 48, channels), np.uint8)
    impl = wb.impl
    dev = impl.to_device(image)
    want = ref.lab(image, linear=False)
    for run in (launch.lstar_words, launch.lstar_x16):
        out = wp.empty((32, 48), dtype=float, device=impl.wp_device)
        run(impl, dev, out, linear=False)
        np.testing.assert_allclose(out.numpy(), want[..., 0], atol=1e-3, rtol=0)
    lstar = wp.empty((32, 48), dtype=float, device=impl.wp_device)
    ab = wp.empty((32, 48, 2), dtype=float, device=impl.wp_device)
    launch.lab_words(impl, dev, lstar, ab, linear=False)
    np.testing.assert_allclose(ab.numpy(), want[..., 1:], atol=1e-3, rtol=0)


@pytest.mark.parametrize("method,table", [("hemisphere", "params"), ("sao", "shared"),
                                          ("hemisphere", "fast2")])
def test_ssao_variants(wb, ref, method: str, table: str) -> None:
    depth, normals = _surface(ref)
    params = SSAOParams(method=method, radius=5.0, samples=12, blur=0, seed=5, bias=0.05)
    samples = samples_for(params)
    want = ref.ssao(depth, normals, params)
    impl = wb.impl
    d, n = impl.to_device(depth.astype(np.float32)), impl.to_device(normals.astype(np.float32))
    out = wp.empty(depth.shape, dtype=float, device=impl.wp_device)
    if table == "fast2":
        launch.ssao_fast2(impl, d, n, Camera.orthographic(), params, samples, "clamp", out)
    else:
        launch.ssao_quadclass(impl, d, n, Camera.orthographic(), params, samples, "clamp", out,
                              table=table)
    diff = np.abs(out.numpy() - want)
    assert np.mean(diff <= 1e-3) >= 0.995 and diff.mean() <= 1e-4

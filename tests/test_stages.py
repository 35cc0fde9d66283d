"""Stages 3–6 on every backend: analytic cases, independent references, the NumPy float64
reference within SPEC.md's tolerances."""

from __future__ import annotations

import colour as cs
import numpy as np
import pytest
from tolerances import assert_spec_agrees

import furao
from furao import Camera, PhongComposite, SSAOParams
from furao.backends import Backend
from furao.sampling import gaussian_weights

METHODS = ("hemisphere", "sao")


def direct_convolution(x: np.ndarray, sigma: float, edge: str) -> np.ndarray:
    """The 2-D Gaussian as one direct (non-separable) sum over the full 2-D kernel."""
    w = gaussian_weights(sigma)
    kernel = np.outer(w, w)
    r = w.size // 2
    h, wd = x.shape
    ys, xs = np.arange(h), np.arange(wd)
    out = np.zeros_like(x, dtype=np.float64)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if edge == "clamp":
                yy, xx = np.clip(ys + dy, 0, h - 1), np.clip(xs + dx, 0, wd - 1)
            else:
                yy, xx = np.mod(ys + dy, h), np.mod(xs + dx, wd)
            out += kernel[dy + r, dx + r] * x[np.ix_(yy, xx)]
    return out


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("sigma", [0.6, 1.5, 4.0])
def test_blur_matches_direct_convolution(backend: Backend, rng: np.random.Generator,
                                         edge: str, sigma: float) -> None:
    x = rng.random((23, 37)) * 100
    got = backend.blur(x.astype(np.float32), sigma, edge)
    np.testing.assert_allclose(got, direct_convolution(x, sigma, edge), rtol=0, atol=2e-4)


def test_blur_sigma_zero_is_identity(backend: Backend, rng: np.random.Generator) -> None:
    x = rng.random((9, 11)).astype(np.float32)
    np.testing.assert_array_equal(backend.blur(x, 0.0), x)


def test_blur_wrap_commutes_with_roll(backend: Backend, rng: np.random.Generator) -> None:
    x = rng.random((20, 24)).astype(np.float32)
    a = backend.blur(np.roll(x, (3, -5), axis=(0, 1)), 2.0, "wrap")
    b = np.roll(backend.blur(x, 2.0, "wrap"), (3, -5), axis=(0, 1))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)


def test_blur_keeps_a_constant(backend: Backend) -> None:
    x = np.full((8, 50), 42.0, dtype=np.float32)
    np.testing.assert_allclose(backend.blur(x, 30.0, "clamp"), 42.0, rtol=0, atol=1e-3)


def test_height_options(backend: Backend, rng: np.random.Generator) -> None:
    lstar = (rng.random((10, 13)) * 60 + 20).astype(np.float32)
    np.testing.assert_allclose(backend.height(lstar), lstar / 100, atol=1e-6)
    np.testing.assert_allclose(backend.height(lstar, invert=True), 1 - lstar / 100, atol=1e-6)
    norm = backend.height(lstar, normalize=True)
    assert norm.min() == pytest.approx(0.0, abs=1e-6) and norm.max() == pytest.approx(1.0)
    flat = np.full((4, 5), 37.0, dtype=np.float32)
    np.testing.assert_allclose(backend.height(flat, normalize=True), 0.37, atol=1e-6)


def test_texture_surface_analytic(backend: Backend) -> None:
    # a ramp h = 0.01 x: ∂h/∂x = 0.01 inside, s = 10 → n ∝ (−0.1, 0, −1)
    h = np.tile(np.arange(16, dtype=np.float32) * 0.01, (5, 1))
    depth, normals = backend.texture_surface(h, 10.0, "clamp")
    np.testing.assert_allclose(depth, 11.0 - 10.0 * h, atol=1e-5)
    expected = np.array([-0.1, 0.0, -1.0]) / np.sqrt(1.01)
    np.testing.assert_allclose(normals[:, 1:-1], np.broadcast_to(expected, (5, 14, 3)),
                               atol=1e-6)
    # clamped border: one-sided half difference
    np.testing.assert_allclose(normals[:, 0, 0], -0.05 / np.sqrt(1.0025), atol=1e-6)


def flat_surface(shape: tuple[int, int], z: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    depth = np.full(shape, z, dtype=np.float32)
    normals = np.zeros((*shape, 3), dtype=np.float32)
    normals[..., 2] = -1.0
    return depth, normals


@pytest.mark.parametrize("method", METHODS)
def test_flat_plane_is_unoccluded(backend: Backend, method: str) -> None:
    depth, normals = flat_surface((24, 31))
    for camera in (None, Camera.perspective(30.0, 30.0, 15.5, 12.0)):
        ao = backend.ssao(depth, normals, SSAOParams(method=method, radius=3.0, bias=0.01),
                          camera=camera)
        np.testing.assert_array_equal(ao, 1.0)


def height_surface(h: np.ndarray, backend: Backend,
                   s: float = 24.0) -> tuple[np.ndarray, np.ndarray]:
    return backend.texture_surface(h.astype(np.float32), s, "clamp")


@pytest.mark.parametrize("method", METHODS)
def test_groove_floor_darker_than_rim(backend: Backend, method: str) -> None:
    h = np.ones((40, 64), dtype=np.float32)
    h[:, 30:34] = 0.0
    depth, normals = height_surface(h, backend, s=8.0)
    ao = backend.ssao(depth, normals, SSAOParams(method=method, radius=16.0, blur=0))
    floor = ao[10:30, 30:34].mean()
    rim = ao[10:30, 20:26].mean()
    assert floor < rim - 0.1
    assert rim > 0.95


@pytest.mark.parametrize("method", METHODS)
def test_step_foot_darker_than_top(backend: Backend, method: str) -> None:
    h = np.zeros((40, 64), dtype=np.float32)
    h[:, :32] = 1.0
    depth, normals = height_surface(h, backend, s=8.0)
    ao = backend.ssao(depth, normals, SSAOParams(method=method, radius=16.0, blur=0))
    foot = ao[10:30, 32:36].mean()
    top = ao[10:30, 26:30].mean()
    assert foot < top - 0.05
    assert top > 0.99


@pytest.mark.parametrize("method", METHODS)
def test_ao_in_unit_interval_and_masked_is_one(backend: Backend, rng: np.random.Generator,
                                               method: str) -> None:
    h = rng.random((33, 29)).astype(np.float32)
    depth, normals = height_surface(h, backend, s=40.0)
    mask = rng.random((33, 29)) < 0.3
    ao = backend.ssao(depth, normals, SSAOParams(method=method, intensity=20.0), mask=mask)
    assert np.all(np.isfinite(ao)) and ao.min() >= 0.0 and ao.max() <= 1.0
    np.testing.assert_array_equal(ao[mask], 1.0)
    assert ao[~mask].min() < 0.9


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("method", METHODS)
def test_ssao_agrees_with_float64_reference(backend: Backend, reference: Backend,
                                            small_fur: furao.HeightMap, method: str,
                                            edge: str) -> None:
    lstar = reference.lstar(small_fur.image)
    h = reference.height(lstar)
    depth, normals = reference.texture_surface(h, 24.0, edge)
    params = SSAOParams(method=method, samples=32, radius=9.0, seed=5)
    ref = reference.ssao(depth, normals, params, edge=edge)
    got = backend.ssao(depth.astype(np.float32), normals.astype(np.float32), params, edge=edge)
    assert_spec_agrees(got, ref, method)


@pytest.mark.parametrize("method", METHODS)
def test_perspective_ssao_agrees(backend: Backend, reference: Backend,
                                 rng: np.random.Generator, method: str) -> None:
    h, w = 30, 40
    ys, xs = np.mgrid[0:h, 0:w]
    depth = 10.0 + 0.8 * np.sin(xs / 3.0) * np.cos(ys / 4.0) + 0.05 * xs
    camera = Camera.perspective(50.0, 50.0, w / 2, h / 2)
    normals = np.dstack([-0.3 * np.cos(xs / 3.0), 0.2 * np.sin(ys / 4.0), -np.ones_like(depth)])
    mask = np.zeros((h, w), dtype=bool)
    mask[:4, :6] = True
    params = SSAOParams(method=method, samples=24, radius=0.7, seed=2)
    ref = reference.ssao(depth, normals, params, camera=camera, mask=mask)
    got = backend.ssao(depth.astype(np.float32), normals.astype(np.float32), params,
                       camera=camera, mask=mask)
    assert_spec_agrees(got, ref, method)
    assert ref[~mask].min() < 0.99


def box_reference(ao: np.ndarray, mask: np.ndarray, b: int) -> np.ndarray:
    h, w = ao.shape
    out = np.ones_like(ao)
    for y in range(h):
        for x in range(w):
            if mask[y, x]:
                continue
            total = count = 0.0
            for dy in range(-(b // 2), (b + 1) // 2):
                for dx in range(-(b // 2), (b + 1) // 2):
                    yy, xx = min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1)
                    if not mask[yy, xx]:
                        total += ao[yy, xx]
                        count += 1
            out[y, x] = total / count
    return out


@pytest.mark.parametrize("b", [2, 3, 4])
@pytest.mark.parametrize("masked", [True, False])
def test_denoise_is_masked_box_average(backend: Backend, rng: np.random.Generator,
                                       b: int, masked: bool) -> None:
    # a flat surface makes the raw AO exactly 1, so test the pass through its own entry
    ao = rng.random((13, 17)).astype(np.float32)
    mask = rng.random((13, 17)) < 0.25 if masked else np.zeros((13, 17), dtype=bool)
    impl = backend.impl
    got = impl.to_numpy(impl.denoise(impl.to_device(ao),
                                     impl.to_device(mask.astype(np.uint8)) if masked else None,
                                     b))
    np.testing.assert_allclose(got, box_reference(ao.astype(np.float64), mask, b), atol=1e-6)


def test_composite_ambient_only_returns_albedo(backend: Backend,
                                               rng: np.random.Generator) -> None:
    albedo = rng.random((7, 9, 3)).astype(np.float32)
    depth, normals = flat_surface((7, 9))
    out = backend.composite(albedo, np.ones((7, 9), np.float32), normals,
                            PhongComposite(ka=1.0, kd=0.0, ks=0.0))
    np.testing.assert_allclose(out, cs.cctf_encoding(albedo, function="sRGB"), atol=1e-5)


def test_srgb_round_trip(backend: Backend) -> None:
    codes = np.arange(256, dtype=np.uint8).reshape(16, 16)
    lab = backend.lab(codes, linear=False)
    albedo = backend.albedo(lab[..., 0], lab[..., 1:])
    depth, normals = flat_surface((16, 16))
    out = backend.composite(albedo, np.ones((16, 16), np.float32), normals,
                            PhongComposite(ka=1.0, kd=0.0))
    np.testing.assert_allclose(out[..., 0] * 255.0, codes, atol=0.02)


@pytest.mark.parametrize("ks", [0.0, 0.7])
def test_composite_agrees_with_reference(backend: Backend, reference: Backend,
                                         rng: np.random.Generator, ks: float) -> None:
    shape = (11, 14)
    albedo = rng.random((*shape, 3))
    ao = rng.random(shape)
    normals = rng.normal(size=(*shape, 3))
    normals[..., 2] = -np.abs(normals[..., 2]) - 0.2
    depth = 5.0 + rng.random(shape)
    mask = rng.random(shape) < 0.2
    phong = PhongComposite(ka=0.5, kd=0.7, ks=ks, shininess=12.0, light_dir=(0.3, -0.4, -1.0),
                           background=(0.1, 0.2, 0.3))
    for camera in (Camera.orthographic(), Camera.perspective(20.0, 20.0, 7.0, 5.5)):
        ref = reference.composite(albedo, ao, normals, phong, camera, depth, mask)
        got = backend.composite(albedo.astype(np.float32), ao.astype(np.float32),
                                normals.astype(np.float32), phong, camera,
                                depth.astype(np.float32), mask)
        np.testing.assert_allclose(got, ref, atol=1e-4)
        np.testing.assert_allclose(got[mask], np.broadcast_to([0.1, 0.2, 0.3], got[mask].shape),
                                   atol=1e-6)


def test_sample_uv_bilinear_wrap(backend: Backend, rng: np.random.Generator) -> None:
    tex = rng.random((8, 10, 3))
    # texel centres: u = (x + 0.5) / W, v = 1 − (y + 0.5) / H hit texels exactly
    ys, xs = np.mgrid[0:8, 0:10]
    uv = np.dstack([(xs + 0.5) / 10, 1 - (ys + 0.5) / 8])
    np.testing.assert_allclose(backend.sample_uv(tex, uv), tex, atol=1e-5)
    # halfway between the last and first column wraps: the average of both
    mid = backend.sample_uv(tex, np.array([[[1.0, 1 - 0.5 / 8]]]))
    np.testing.assert_allclose(mid[0, 0], (tex[0, 0] + tex[0, -1]) / 2, atol=1e-5)
    # uv_scale 2 repeats the texture twice
    twice = backend.sample_uv(tex, uv / 2, uv_scale=2.0)
    np.testing.assert_allclose(twice[:, :], backend.sample_uv(tex, uv), atol=1e-4)


def test_displace_moves_toward_camera(backend: Backend) -> None:
    impl = backend.impl
    depth, normals = flat_surface((3, 4), z=10.0)
    normals[0, 0] = (0.6, 0.0, -0.8)
    h = np.full((3, 4), 0.5, dtype=np.float32)
    out = impl.to_numpy(impl.displace(impl.to_device(depth), impl.to_device(normals),
                                      impl.to_device(h), None, height_scale=2.0))
    assert out[0, 0] == pytest.approx(10.0 - 2.0 * 0.5 * 0.8, abs=1e-5)
    assert out[1, 1] == pytest.approx(9.0, abs=1e-5)


def test_repeated_runs_are_bit_identical(backend: Backend, small_fur: furao.HeightMap) -> None:
    params = SSAOParams(samples=16)
    first = furao.render(small_fur, params, outputs=("ao", "composite"), backend=backend)
    second = furao.render(small_fur, params, outputs=("ao", "composite"), backend=backend)
    np.testing.assert_array_equal(first.ao, second.ao)
    np.testing.assert_array_equal(first.composite, second.composite)

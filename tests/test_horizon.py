"""The horizon estimator and the corrected reference AO, against answers known in closed form.

Analytic cases: a plane (flat or tilted, any camera) is unoccluded (A = 1); at the apex of a
long V-groove whose walls rise at angle α, the cosine-weighted visible fraction is cos α
(the walls hide every direction closer than α to the ground, on both sides). The reference
must get both; horizon must get both, and converge to the reference on fur. Backends agree
with the NumPy float64 reference within SPEC's tolerances, in the texture and mesh views.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from tolerances import assert_ao_agrees, check_ao

import furao
from furao import Camera, SSAOParams
from furao.backends import Backend
from furao.params import MAX_HEIGHT_SCALE, MAX_LENGTH, Length
from furao.reference import reference_ao
from furao.samples import fur

TANS = (0.5, 1.0, 2.0, 4.0)


def v_groove(tan_alpha: float, rows: int = 48, half: int = 40,
             scale: float = 400.0) -> tuple[np.ndarray, float]:
    """A groove along y with its apex at column ``half``: h = |x − half|·tan α / s."""
    x = np.abs(np.arange(2 * half + 1, dtype=np.float64) - half)
    return np.tile(x * tan_alpha / scale, (rows, 1)), scale


def plane_height(ax: float, ay: float, size: int = 40) -> tuple[np.ndarray, float]:
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    h = ax * xs + ay * ys
    h -= h.min()
    scale = max(float(h.max()), 1.0)
    return h / scale, scale


# -- the reference -------------------------------------------------------------------------


@pytest.mark.parametrize(("ax", "ay"), [(0.0, 0.0), (0.4, 0.0), (0.3, -0.7), (1.5, 0.5)])
def test_reference_plane_is_open(ax: float, ay: float) -> None:
    h, s = plane_height(ax, ay)
    # rays from the interior never reach the border (where clamping bends the plane)
    a = reference_ao(h, height_scale=s, radius=8.0, rays=256, region=(12, 28, 12, 28))
    assert a.min() == 1.0


@pytest.mark.parametrize("tan_alpha", TANS)
def test_reference_v_groove_apex_is_cos_alpha(tan_alpha: float) -> None:
    h, s = v_groove(tan_alpha)
    apex = h.shape[1] // 2
    a = reference_ao(h, height_scale=s, radius=20.0, rays=1024, edge="wrap",
                     region=(0, h.shape[0], apex, apex + 1))
    want = 1.0 / math.sqrt(1.0 + tan_alpha * tan_alpha)
    assert abs(float(a.mean()) - want) <= 2e-3, (float(a.mean()), want)


def test_reference_rejects_bad_arguments() -> None:
    h = np.zeros((8, 8))
    with pytest.raises(ValueError, match="reference_ao.step"):
        reference_ao(h, height_scale=1.0, radius=2.0, step=0.0)
    with pytest.raises(ValueError, match="reference_ao.region"):
        reference_ao(h, height_scale=1.0, radius=2.0, region=(0, 9, 0, 8))


# -- horizon: analytic cases on every backend ----------------------------------------------


def plane_surface(ax: float, ay: float, size: int = 32, z0: float = 50.0,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Depth z0 + ax·x + ay·y and its exact normal (∂Z/∂x, ∂Z/∂y, −1) normalised."""
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    depth = z0 + ax * xs + ay * ys
    n = np.stack([np.full_like(depth, ax), np.full_like(depth, ay), -np.ones_like(depth)], -1)
    return depth.astype(np.float32), (n / np.linalg.norm(n, axis=-1, keepdims=True)
                                      ).astype(np.float32)


@pytest.mark.parametrize(("ax", "ay"), [(0.0, 0.0), (0.3, 0.1), (-1.0, 2.0)])
def test_horizon_plane_is_open(backend: Backend, ax: float, ay: float) -> None:
    depth, normals = plane_surface(ax, ay)
    params = SSAOParams(method="horizon", radius=5.0, slices=4, steps=6, seed=2)
    ao = backend.ssao(depth, normals, params)
    check_ao(ao, None)
    inner = ao[8:24, 8:24]
    if ax == ay == 0.0:
        assert inner.min() == 1.0
    else:
        assert inner.min() >= 1.0 - 2e-5, inner.min()


@pytest.mark.parametrize(("fx", "fy"), [(60.0, 120.0), (120.0, 40.0)])
def test_horizon_perspective_plane_is_open_with_non_square_pixels(backend: Backend, fx: float,
                                                                  fy: float) -> None:
    # the slice plane holds the taps' view-space direction (d_x/fx, d_y/fy, 0), which is
    # SPEC's (d_x, d_y, 0) only where fx = fy: with it a plane's own taps looked like
    # occluders (A down to 0.969)
    c, size = 16.0, 32
    cam = Camera.perspective(fx, fy, c, c)
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    z = 40.0 / (1.0 - 0.2 * (xs + 0.5 - c) / fx - 0.1 * (ys + 0.5 - c) / fy)
    n = np.array([0.2, 0.1, -1.0]) / math.sqrt(0.2 ** 2 + 0.1 ** 2 + 1.0)
    n = np.broadcast_to(n, (size, size, 3))
    params = SSAOParams(method="horizon", radius=2.0, slices=4, steps=6)
    ao = backend.ssao(z.astype(np.float32), n.astype(np.float32), params, camera=cam)
    check_ao(ao, None)
    assert ao[8:24, 8:24].min() >= 1.0 - 1e-4, float(ao[8:24, 8:24].min())


def test_horizon_perspective_plane_is_open(backend: Backend) -> None:
    # a plane z = 40 + 0.2·X seen in perspective: the view depth of pixel (u, v) solves
    # z = 40 + 0.2·(u − cx)·z/f
    f, c, size = 40.0, 16.0, 32
    cam = Camera.perspective(f, f, c, c)
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    z = 40.0 / (1.0 - 0.2 * (xs + 0.5 - c) / f)
    n = np.broadcast_to(np.array([0.2, 0.0, -1.0]) / math.hypot(0.2, 1.0), (size, size, 3))
    params = SSAOParams(method="horizon", radius=2.0, slices=4, steps=6)
    ao = backend.ssao(z.astype(np.float32), n.astype(np.float32), params, camera=cam)
    check_ao(ao, None)
    assert ao[8:24, 8:24].min() >= 1.0 - 1e-4


@pytest.mark.parametrize("tan_alpha", TANS)
def test_horizon_v_groove_apex_is_cos_alpha(backend: Backend, tan_alpha: float) -> None:
    # every tap on a wall sees the wall's own angle, so only the slice quadrature is left
    h, s = v_groove(tan_alpha, rows=8, half=24, scale=200.0)
    depth, normals = backend.texture_surface(h.astype(np.float32), s, "wrap")
    params = SSAOParams(method="horizon", radius=10.0, slices=64, steps=4)
    ao = backend.ssao(depth, normals, params, edge="wrap")
    want = 1.0 / math.sqrt(1.0 + tan_alpha * tan_alpha)
    assert abs(float(ao[:, 24].mean()) - want) <= 5e-3, (float(ao[:, 24].mean()), want)


def test_horizon_converges_to_the_reference_on_fur(reference: Backend) -> None:
    # S = 32, M = 64 within RMSE 0.01 of the ray-traced AO on a crop of the built-in fur
    height = fur(96, 0).height.astype(np.float64)
    depth, normals = reference.texture_surface(height, 24.0, "wrap")
    mask = np.ones(height.shape, dtype=np.uint8)
    mask[36:60, 36:60] = 0
    params = SSAOParams(method="horizon", radius=12.0, slices=32, steps=64)
    ao = reference.ssao(depth, normals, params, mask=mask, edge="wrap")[36:60, 36:60]
    truth = reference_ao(height, height_scale=24.0, radius=12.0, rays=1024, edge="wrap",
                         region=(36, 60, 36, 60))
    rmse = float(np.sqrt(np.mean((ao - truth) ** 2)))
    assert rmse <= 0.01, rmse


# -- horizon: agreement between backends ---------------------------------------------------


def assert_spec(got: np.ndarray, want: np.ndarray) -> None:
    diff = np.abs(got.astype(np.float64) - want)
    assert np.mean(diff <= 1e-3) >= 0.995, f"{np.mean(diff <= 1e-3):.4f} within 1e-3"
    assert diff.mean() <= 1e-4, f"mean |ΔA| {diff.mean():.3g}"


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("camera", ["orthographic", "perspective"])
def test_horizon_agrees_with_numpy_float64(backend: Backend, reference: Backend, edge: str,
                                           camera: str) -> None:
    height = fur(48, 1).height
    depth, normals = reference.texture_surface(height.astype(np.float64), 16.0, edge)
    if camera == "orthographic":
        cam, radius = Camera.orthographic(), 8.0
    else:  # the mesh view's camera: perspective, the relief 16 seen from ~70
        cam, radius = Camera.perspective(60.0, 64.0, 23.0, 25.0), 3.0
        depth = depth + 55.0
    mask = np.zeros(depth.shape, dtype=np.uint8)
    mask[5:12, 3:40] = 1
    d32, n32 = depth.astype(np.float32), normals.astype(np.float32)
    params = SSAOParams(method="horizon", radius=radius, slices=5, steps=7, seed=9)
    want = reference.ssao(d32, n32, params, camera=cam, mask=mask, edge=edge)
    got = backend.ssao(d32, n32, params, camera=cam, mask=mask, edge=edge)
    check_ao(got, mask.astype(bool))
    assert_spec(got, want)


def test_horizon_all_masked_and_far_masked_depth(backend: Backend) -> None:
    depth, normals = plane_surface(0.2, 0.0, size=16)
    params = SSAOParams(method="horizon", radius=6.0, slices=3, steps=4)
    everything = np.ones(depth.shape, dtype=np.uint8)
    np.testing.assert_array_equal(backend.ssao(depth, normals, params, mask=everything), 1.0)
    # masked pixels may hold any depth (a far background): their taps fall outside R
    mask = np.zeros(depth.shape, dtype=np.uint8)
    mask[:, 10:] = 1
    far = depth.copy()
    far[:, 10:] = np.float32(3e38)
    ao = backend.ssao(far, normals, params, mask=mask)
    check_ao(ao, mask.astype(bool))


# -- horizon: extremes ---------------------------------------------------------------------


@pytest.mark.parametrize("radius", [1e-44, 1e-30, 1e-20])
def test_horizon_radius_far_below_a_pixel_is_open(backend: Backend, radius: float) -> None:
    # every tap lands on the pixel's own centre: no horizon is seen, A = 1 exactly
    height = fur(16, 2).height
    depth, normals = backend.texture_surface(height, 6.0)
    for cam in (Camera.orthographic(), Camera.perspective(20.0, 20.0, 8.0, 6.0)):
        params = SSAOParams(method="horizon", radius=radius, slices=3, steps=3)
        ao = backend.ssao(depth, normals, params, camera=cam)
        assert ao.min() == 1.0, (radius, cam.kind, float(ao.min()))


@pytest.mark.parametrize("nz_tilt", [0.0, 1e-6])
def test_horizon_normals_facing_away_are_open(backend: Backend, nz_tilt: float) -> None:
    # a normal opposite V (user-given normals only): γ = ±π and an unoccluded arc of −1, so
    # A = 1 by SPEC's rule for a denominator ≤ 0, as a normal a hair off it gets; a backend
    # that took γ = 0 there (sign(0) = 0, cos γ from γ) would shade it as facing the camera
    height = np.random.default_rng(5).random((12, 12)).astype(np.float32)
    depth, _ = backend.texture_surface(height, 4.0)
    away = np.array([nz_tilt, 0.0, 1.0]) / math.hypot(nz_tilt, 1.0)
    normals = np.ascontiguousarray(np.broadcast_to(away, (12, 12, 3)), dtype=np.float32)
    params = SSAOParams(method="horizon", radius=3.0, slices=3, steps=6, seed=2)
    np.testing.assert_array_equal(np.asarray(backend.ssao(depth, normals, params)), 1.0)


@pytest.mark.parametrize("radius", [0.05, 1e-4])
def test_horizon_small_radius_is_not_open(reference: Backend, radius: float) -> None:
    # below a pixel the AO tends to that of the bilinear surface's corner at each pixel
    # centre (docs/algorithm.md), which the ray-marched reference sees too: not to 1
    height = np.random.default_rng(5).random((12, 12))
    depth, normals = reference.texture_surface(height, 4.0)
    params = SSAOParams(method="horizon", radius=radius, slices=32, steps=32)
    ao = np.asarray(reference.ssao(depth, normals, params))
    want = reference_ao(height, height_scale=4.0, radius=radius, rays=4096, step=radius / 10)
    assert ao.min() < 0.5
    assert float(np.abs(ao - want).mean()) <= 5e-3
    assert float(np.abs(ao - want).max()) <= 0.03


@pytest.mark.parametrize("radius", [1e6, 1e20, MAX_LENGTH])
@pytest.mark.parametrize("height_scale", [1.0, 1e8, MAX_HEIGHT_SCALE])
def test_horizon_huge_lengths_stay_finite(backend: Backend, reference: Backend, radius: float,
                                          height_scale: float) -> None:
    height = fur(16, 4).height
    depth, normals = backend.texture_surface(height, height_scale)
    params = SSAOParams(method="horizon", radius=radius, height_scale=height_scale,
                        slices=3, steps=4)
    for edge in ("clamp", "wrap"):
        got = backend.ssao(depth, normals, params, edge=edge)
        check_ao(got, None)
        # float32 depths of ~1e8 carry ulps of 8: the tolerance follows the conditioning
        assert_ao_agrees(backend, reference, got, depth, normals, params,
                         Camera.orthographic(), None, edge)


def test_lengths_beyond_float32_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"SSAOParams.radius = 1e\+31 .* <= 1e\+30"):
        SSAOParams(radius=1e31)
    with pytest.raises(ValueError, match=r"SSAOParams.height_scale = 1e\+16 .* <= 1e\+15"):
        SSAOParams(height_scale=1e16)
    with pytest.raises(ValueError, match=r"SSAOParams.bias = 1e\+39"):
        SSAOParams(bias=1e39)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("slices", 0, r"SSAOParams.slices = 0 .* \[1, 256\]"),
    ("slices", 257, r"SSAOParams.slices = 257"),
    ("steps", 0, r"SSAOParams.steps = 0 .* \[1, 1024\]"),
    ("steps", 2.5, r"SSAOParams.steps = 2.5"),
    ("radius", "0%", r"SSAOParams.radius = '0%' .* > 0%"),
    ("radius", "12 parsecs", r"SSAOParams.radius = '12 parsecs' .* 'Npx' or 'N%'"),
    ("height_scale", "-3%", r"SSAOParams.height_scale = '-3%' .* 0 .. 1000"),
    ("radius", "2000%", r"SSAOParams.radius = '2000%' .* 0 .. 1000"),
])
def test_bad_horizon_and_length_values(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SSAOParams(**{field: value})


# -- relative lengths ----------------------------------------------------------------------


def test_lengths_parse_and_resolve() -> None:
    assert Length.parse("12px") == 12.0 and Length.parse(" 12 ") == 12.0
    assert Length.parse("2.5%") == Length(2.5)
    p = SSAOParams(radius="2.5%", height_scale="10px")
    assert p.is_relative and p.height_scale == 10.0
    q = p.in_pixels(400, 200)
    assert q.radius == pytest.approx(5.0) and q.height_scale == 10.0 and not q.is_relative
    # bias and intensity are those of a 256-px texture and scale with it
    assert q.bias == pytest.approx(0.25 * 200 / 256)
    assert q.intensity == pytest.approx(4 * 200 / 256)
    big = p.in_pixels(1024, 512)
    assert big.bias == pytest.approx(0.5) and big.intensity == pytest.approx(8.0)
    assert q.in_pixels(1, 1) is q
    with pytest.raises(ValueError, match="relative to the texture"):
        float(p.radius)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="perspective view takes its radius in scene units"):
        p.in_pixels(10, 10, perspective=True)


def test_default_lengths_follow_the_texture() -> None:
    hm_small = furao.HeightMap.from_sample(48)
    plan = furao.render(hm_small, outputs=("ao",), backend="numpy").plan
    ssao = next(s for s in plan.stages if s.name == "ssao")
    want = furao.SSAOParams().in_pixels(48, 48).radius
    assert f"R = {want:g}" in ssao.reason and "horizon, S = 2, M = 16" in ssao.reason


def _upscaled(image: np.ndarray, factor: int) -> np.ndarray:
    from PIL import Image

    h, w = image.shape[:2]
    big = Image.fromarray(image).resize((w * factor, h * factor), Image.Resampling.BICUBIC)
    return np.asarray(big)


@pytest.mark.parametrize("method", ["horizon", "hemisphere", "sao"])
def test_defaults_give_the_same_ao_at_two_resolutions(method: str) -> None:
    # a real fur photo (a crop of scikit-image's cat) at 2× and at 8×: with the default
    # (relative) radius, height scale, bias and intensity, the AO of the larger one box-
    # averaged to the smaller differs by mean |ΔA| <= 0.02 (docs/benchmarks.md: 512 vs 4096)
    data = pytest.importorskip("skimage.data")
    photo = np.ascontiguousarray(data.chelsea()[100:200, 100:250])
    be = "warp:cpu" if "warp:cpu" in furao.backends.available() else "numpy"
    params = SSAOParams(method=method)
    small, big = (furao.render(furao.HeightMap.from_array(_upscaled(photo, f)), params,
                               outputs=("ao",), backend=be).ao for f in (2, 8))
    back = big.reshape(small.shape[0], 4, small.shape[1], 4).mean(axis=(1, 3))
    assert float(np.mean(np.abs(back - small))) <= 0.02

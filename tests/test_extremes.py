"""Stiff and extreme inputs on every backend.

The CIE breakpoint, black, white, 1-LSB steps, HDR; depths from 1e-4 to 1e6, height scales 0
and huge, radii below a pixel and beyond the image, 1 and 1024 samples, blur σ from 1e-3 to
beyond the image, 1×1 and 1×N images, every or no pixel masked, constant images, near-zero
and zero-length normals. Every result is finite, A stays in [0, 1], and each agrees with the
NumPy float64 reference (tests/tolerances.py) or an analytic value. Invalid input (NaN, Inf,
zero-length normals on unmasked pixels) gets one clear line of FuraoError.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import colour as cs
import numpy as np
import pytest
from tolerances import (
    EPS32,
    assert_ao_agrees,
    assert_within,
    check_ao,
    lab_tolerance,
    same_bits,
)

from furao import Camera, FuraoError, PhongComposite, SSAOParams, colour
from furao.backends import Backend
from furao.params import MAX_SAMPLES
from furao.sampling import gaussian_weights

METHODS = ("hemisphere", "sao", "horizon")
WHITE = np.array(colour.WHITE_XY)


def lab_cs(rgb_linear: np.ndarray) -> np.ndarray:
    """colour-science's L*a*b* of linear sRGB (same matrix and white point)."""
    xyz = np.einsum("ij,...j->...i", colour.RGB_TO_XYZ, np.asarray(rgb_linear, np.float64))
    return cs.XYZ_to_Lab(xyz, illuminant=WHITE)


def grey(values: np.ndarray, dtype: type = np.float32) -> np.ndarray:
    """A 1×N neutral linear RGB image."""
    return np.repeat(np.asarray(values, dtype=dtype)[None, :, None], 3, axis=2)


def fur_surface(shape: tuple[int, int] = (32, 40), s: float = 12.0,
                seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rough height field's texture view (float64 SPEC formulas), plus the height."""
    rng = np.random.default_rng(seed)
    h = rng.random(shape)
    h = (h + np.roll(h, 1, 0) + np.roll(h, 1, 1)) / 3
    p = np.pad(h, 1, mode="edge")
    n = np.stack([-s * (p[1:-1, 2:] - p[1:-1, :-2]) / 2, -s * (p[2:, 1:-1] - p[:-2, 1:-1]) / 2,
                  -np.ones(shape)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (1.0 + s - s * h).astype(np.float32), n.astype(np.float32), h.astype(np.float32)


def one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg, f"error message is not one line: {msg!r}"
    return msg


# -- CIE L*a*b* -----------------------------------------------------------------------------


def test_lab_continuous_across_cie_breakpoint(backend: Backend, reference: Backend) -> None:
    eps = np.float32(colour.LAB_EPSILON)
    # the 200 float32 neighbours each side of (6/29)^3, then relative steps out to 1e-3;
    # a neutral grey crosses the X, Y and Z breakpoints within 5e-5 of each other
    ulps = [eps]
    for direction in (0.0, 1.0):
        v = eps
        for _ in range(200):
            v = np.nextafter(v, np.float32(direction))
            ulps.append(v)
    rel = np.float32(colour.LAB_EPSILON) * (1 + np.linspace(-1e-3, 1e-3, 801)).astype(np.float32)
    y = np.unique(np.concatenate([np.array(ulps, np.float32), rel]))
    got = backend.lab(grey(y), linear=True)[0]
    ref = reference.lab(grey(y), linear=True)[0]
    assert_within("breakpoint.lab", backend, got, ref, 1e-3, y.size)
    lstar = got[:, 0].astype(np.float64)
    # continuous: no step larger than the slope times the input step, plus rounding
    slope = 116 * colour.LAB_SLOPE
    steps = np.abs(np.diff(lstar))
    assert np.all(steps <= slope * np.diff(y.astype(np.float64)) + 4e-5 * 8), steps.max()
    assert np.all(np.diff(lstar) >= -4e-5 * 8), "L* must not decrease as Y grows"
    # L*(t) = 8 exactly at the breakpoint on both branches
    at = int(np.argmin(np.abs(y - eps)))
    assert lstar[at] == pytest.approx(8.0, abs=1e-4)
    # a*, b* stay continuous too (the three breakpoints of a neutral grey)
    assert np.abs(np.diff(got[:, 1:], axis=0)).max() <= 1e-3


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32", "float64"])
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_black_and_white(backend: Backend, dtype: str, channels: int) -> None:
    top = np.iinfo(dtype).max if dtype.startswith("uint") else 1.0
    img = np.zeros((3, 5, channels), dtype=dtype)
    img[1:] = top  # rows 1, 2 white; alpha (if any) is opaque there and 0 on the black row
    for linear in (False, True):
        got = backend.lab(img, linear=linear)
        expected = lab_cs(np.broadcast_to([[[0.0]], [[1.0]], [[1.0]]], (3, 5, 3)))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-3)
        assert np.all(got[0] == np.abs(got[0])) or np.abs(got[0]).max() <= 1e-3
        np.testing.assert_allclose(backend.lstar(img, linear=linear),
                                   expected[..., 0], rtol=0, atol=1e-3)


@pytest.mark.parametrize("bits", [8, 16])
def test_one_lsb_steps(backend: Backend, reference: Backend, bits: int) -> None:
    top = 2**bits - 1
    codes = np.arange(top + 1, dtype=np.uint32)
    dtype = np.uint8 if bits == 8 else np.uint16
    side = 16 if bits == 8 else 256
    plane = codes.astype(dtype).reshape(side, side)
    for channel in (None, 0, 1, 2):
        if channel is None:
            img = plane
        else:
            img = np.zeros((side, side, 3), dtype=dtype)
            img[..., channel] = plane
        got = backend.lstar(img).ravel().astype(np.float64)
        ref = reference.lstar(img).ravel()
        assert_within(f"lsb{bits}.lstar", backend, got, ref, 1e-3, (bits, channel))
        # every code step raises L*: strictly increasing, like the reference
        assert np.all(np.diff(ref) > 0)
        assert np.all(np.diff(got) > 0), (
            f"L* not strictly increasing at code {int(np.argmin(np.diff(got)))}"
        )
        assert got[0] == pytest.approx(0.0, abs=1e-4)


def test_linear_hdr_above_one(backend: Backend, reference: Backend) -> None:
    y = np.concatenate([np.linspace(0.5, 4.0, 64), np.geomspace(4.0, 1e6, 65)[1:]])
    rgb = grey(y)
    rgb[0, ::3, 0] *= 1.5  # some chroma too
    rgb[0, 1::3, 2] *= 0.25
    got = backend.lab(rgb, linear=True)
    ref = reference.lab(rgb, linear=True)
    assert np.all(np.isfinite(got))
    assert_within("hdr.lab", backend, got, ref, lab_tolerance(ref), "hdr")
    lstar = backend.lstar(grey(y), linear=True)[0]
    assert np.all(np.diff(lstar) > 0) and lstar[-1] > 100.0
    # sRGB-encoded float input above 1 is clipped to white, with a warning
    with pytest.warns(UserWarning, match="clipped"):
        clipped = backend.lstar(grey([0.5, 2.0]), linear=False)
    assert clipped[0, 1] == pytest.approx(100.0, abs=1e-3)


# -- height, blur ---------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(1, 1), (1, 17), (23, 1)])
def test_tiny_images_every_stage(backend: Backend, reference: Backend,
                                 shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    lab = backend.lab(img, linear=False)
    assert_within("tiny.lab", backend, lab, reference.lab(img, linear=False), 1e-3, shape)
    lstar = lab[..., 0].astype(np.float32)
    h = backend.height(lstar, normalize=True)
    assert np.all(np.isfinite(h)) and h.min() >= 0 and h.max() <= 1
    for edge in ("clamp", "wrap"):
        for sigma in (1e-3, 0.7, 3.0, 200.0):
            assert_within("tiny.blur", backend, backend.blur(lstar, sigma, edge),
                          reference.blur(lstar, sigma, edge), 1e-3, (shape, sigma, edge))
        depth, normals = backend.texture_surface(h, 10.0, edge)
        rd, rn = reference.texture_surface(h, 10.0, edge)
        assert_within("tiny.depth", backend, depth, rd, 1e-5, shape)
        assert_within("tiny.normals", backend, normals, rn, 1e-6, shape)
        for method in METHODS:
            params = SSAOParams(method=method, samples=16, radius=3.0, blur=4)
            got = backend.ssao(depth, normals, params, edge=edge)
            assert_ao_agrees(backend, reference, got, depth, normals, params,
                             Camera.orthographic(), None, edge)
    albedo = backend.albedo(lab[..., 0], lab[..., 1:])
    out = backend.composite(albedo, np.ones(shape, np.float32), normals)
    assert out.shape == (*shape, 3) and np.all((out >= 0) & (out <= 1))


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_blur_sigma_tiny_and_beyond_the_image(backend: Backend, reference: Backend,
                                              edge: str) -> None:
    rng = np.random.default_rng(2)
    x = (rng.random((9, 13)) * 100).astype(np.float32)
    # σ = 1e-3: the off-centre taps are exp(−5e5) = 0, the identity
    np.testing.assert_allclose(backend.blur(x, 1e-3, edge), x, rtol=0, atol=1e-5)
    for sigma in (50.0, 1024.0):
        got = backend.blur(x, sigma, edge)
        ref = reference.blur(x, sigma, edge)
        taps = gaussian_weights(sigma).size
        assert_within("blur.huge", backend, got, ref, (2 * taps + 4) * EPS32 * 100, sigma)
        # a convex combination: inside the input's range
        assert got.min() >= x.min() - 1e-3 and got.max() <= x.max() + 1e-3
    if edge == "wrap":
        # σ far beyond a period: every pixel tends to the image mean
        np.testing.assert_allclose(backend.blur(x, 1024.0, edge), x.mean(), rtol=0, atol=5e-3)


def test_constant_images(backend: Backend) -> None:
    for value in (0, 1, 128, 255):
        img = np.full((12, 7, 3), value, dtype=np.uint8)
        lstar = backend.lstar(img)
        assert np.ptp(lstar) == 0.0, "a constant image must give a constant L*"
        h = backend.height(lstar, normalize=True)
        assert np.ptp(h) == 0.0 and np.all(np.isfinite(h))
        np.testing.assert_allclose(backend.blur(lstar, 5.0, "clamp"), lstar, rtol=0, atol=1e-4)
        depth, normals = backend.texture_surface(h, 24.0, "clamp")
        np.testing.assert_array_equal(normals, np.broadcast_to([0, 0, -1], normals.shape))
        for method in METHODS:
            ao = backend.ssao(depth, normals, SSAOParams(method=method))
            np.testing.assert_array_equal(ao, 1.0)
            # with no bias a flat plane is still open, up to float32 rounding of v·n = 0
            # (at R = 12 px: SAO's rounding grows as 1/R, and the default radius of a 7-px
            # image is 0.33 px)
            ao = backend.ssao(depth, normals, SSAOParams(method=method, bias=0.0, radius=12.0))
            assert ao.min() >= 1.0 - 1e-5


# -- surfaces and SSAO ----------------------------------------------------------------------


@pytest.mark.parametrize("s", [0.0, 1e-6, 1e6, 1e8, 1e12, 1e15])
def test_height_scale_zero_and_huge(backend: Backend, reference: Backend, s: float) -> None:
    _, _, h = fur_surface((16, 24))
    h[:, :5] = 1.0  # a plateau at the top: depth there is exactly the base, 1
    depth, normals = backend.texture_surface(h, s, "clamp")
    assert np.all(np.isfinite(depth)) and np.all(np.isfinite(normals))
    # depth = 1 + s·(1 − h) >= 1 on every pixel, whatever s: SSAO accepts it
    assert depth.min() >= 1.0 - 1e-6, f"depth {depth.min()} < 1 at height scale {s:g}"
    rd, rn = reference.texture_surface(h, s, "clamp")
    assert_within("huge_s.depth", backend, depth, rd, 4 * EPS32 * (1 + s), s)
    assert_within("huge_s.normals", backend, normals, rn, 16 * EPS32, s)
    for method in METHODS:
        params = SSAOParams(method=method, samples=16, radius=4.0, height_scale=s)
        ao = backend.ssao(depth, normals, params)
        check_ao(ao, None)
        if s == 0.0:
            np.testing.assert_array_equal(ao, 1.0)


@pytest.mark.parametrize("s", [1e8, 1e15])
def test_height_normals_never_overflow(backend: Backend, reference: Backend, s: float) -> None:
    # (s·∂h)² is up to 1e30 at the largest height scale: the normal must be a unit vector
    _, _, h = fur_surface((12, 14))
    _, normals = backend.texture_surface(h, s, "wrap")
    _, rn = reference.texture_surface(h, s, "wrap")
    assert np.all(np.isfinite(normals))
    np.testing.assert_allclose(np.linalg.norm(normals.astype(np.float64), axis=-1), 1.0,
                               atol=1e-6)
    assert_within("huge_s.normals", backend, normals, rn, 16 * EPS32, s)


@pytest.mark.parametrize("s", [1e16, 1e20, 1e38])
def test_height_scales_beyond_float32_depth_are_refused(backend: Backend, s: float) -> None:
    # above 1e15 the base depth z0 − s·h is no longer > 0 in float32 (SSAOParams' limit)
    _, _, h = fur_surface((12, 14))
    with pytest.raises(FuraoError, match="texture_surface.height_scale = .* <= 1e.15"):
        backend.texture_surface(h, s, "wrap")


def scaled_scene(k: float, camera: str) -> tuple[np.ndarray, np.ndarray, Camera]:
    depth, normals, _ = fur_surface((24, 32), s=10.0)
    if camera == "orthographic":
        return (depth * np.float32(k)).astype(np.float32), normals, Camera.orthographic(k)
    d = 40.0 + depth.astype(np.float64)  # a relief of 10 at distance ~45
    return (d * k).astype(np.float32), normals, Camera.perspective(60.0, 60.0, 16.0, 12.0)


@pytest.mark.parametrize("camera", ["orthographic", "perspective"])
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("k", [1e-4, 2.0**-13, 1e-2, 1.0, 1e3, 2.0**20, 1e6])
def test_depth_from_1e_minus_4_to_1e6(backend: Backend, reference: Backend, k: float,
                                      method: str, camera: str) -> None:
    # scaling every length (depth, pixel size, radius, bias) by k leaves A unchanged for
    # the hemisphere; SAO's sum scales as 1/length, so intensity scales by k as well
    depth, normals, cam = scaled_scene(k, camera)
    radius = 6.0 if camera == "orthographic" else 3.0
    base = SSAOParams(method=method, samples=24, radius=radius, bias=0.05, intensity=2.0,
                      blur=0, seed=3)
    params = SSAOParams(method=method, samples=24, radius=radius * k, bias=0.05 * k,
                        intensity=2.0 * k, blur=0, seed=3)
    got = backend.ssao(depth, normals, params, camera=cam)
    check_ao(got, None)
    assert_ao_agrees(backend, reference, got, depth, normals, params, cam, None, "clamp")
    # and the scene is the same scene: A agrees with the unscaled reference
    d1, n1, cam1 = scaled_scene(1.0, camera)
    ref1 = reference.ssao(d1, n1, base, camera=cam1)
    diff = np.abs(got.astype(np.float64) - ref1)
    assert np.mean(diff <= 1e-3) >= 0.99 and diff.mean() <= 1e-3
    assert ref1.min() < 0.9  # the scene is occluded somewhere


@pytest.mark.parametrize("camera", ["orthographic", "perspective"])
def test_absolute_depth_1e6_small_relief(backend: Backend, reference: Backend,
                                         camera: str) -> None:
    # float32 keeps 1/16 of a unit at 1e6: A must stay finite and within the conditioned
    # tolerance, never NaN
    depth, normals, _ = fur_surface((20, 24), s=8.0)
    d = (1e6 + depth.astype(np.float64)).astype(np.float32)
    cam = Camera.orthographic() if camera == "orthographic" else \
        Camera.perspective(2e5, 2e5, 12.0, 10.0)
    for method in METHODS:
        params = SSAOParams(method=method, samples=16, radius=6.0, blur=0)
        got = backend.ssao(d, normals, params, camera=cam)
        assert_ao_agrees(backend, reference, got, d, normals, params, cam, None, "clamp")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("radius", [1e-39, 1e-30, 0.01, 0.3, 0.9, 64.0, 1e3, 1e6, 1e20])
def test_radius_below_a_pixel_and_beyond_the_image(backend: Backend, reference: Backend,
                                                    method: str, radius: float) -> None:
    depth, normals, _ = fur_surface((20, 28), s=6.0)
    for edge in ("clamp", "wrap"):
        params = SSAOParams(method=method, samples=16, radius=radius, blur=0)
        got = backend.ssao(depth, normals, params, edge=edge)
        assert_ao_agrees(backend, reference, got, depth, normals, params,
                         Camera.orthographic(), None, edge)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("radius", [1e-20, 1e-30, 1e-38, 1e-39, 1e-44])
def test_radius_far_below_a_pixel_is_open(backend: Backend, method: str, radius: float) -> None:
    # every sample lands on its own pixel centre, so v = 0 exactly: A = 1 on every pixel,
    # including radii below float32's normal range (1.18e-38), which are still valid
    depth, normals, _ = fur_surface((12, 16), s=6.0)
    for camera in (Camera.orthographic(), Camera.perspective(20.0, 20.0, 8.0, 6.0)):
        params = SSAOParams(method=method, samples=8, radius=radius, blur=0)
        got = backend.ssao(depth, normals, params, camera=camera)
        check_ao(got, None)
        assert got.min() == 1.0, (
            f"A = {got.min()} (expected 1) at radius {radius:g} on {backend.name}"
        )


@pytest.mark.parametrize("method", ["hemisphere", "horizon"])
@pytest.mark.parametrize("radius", [1e-300, 1e-40, 1e-36])
def test_radius_below_float32_without_bias_agrees(backend: Backend, reference: Backend,
                                                   method: str, radius: float) -> None:
    # bias 0: every sample sits on its own pixel's depth, a tie every backend must break as
    # the reference does; 1e-300 is 0 in float32 (no 0/0 in the range weight). SAO is left
    # out: its float32 conditioning grows as 1/R², so SPEC leaves it no tolerance here.
    depth, normals, _ = fur_surface((12, 16), s=6.0)
    params = SSAOParams(method=method, samples=8, radius=radius, bias=0.0, blur=0)
    got = backend.ssao(depth, normals, params)
    check_ao(got, None)
    assert_ao_agrees(backend, reference, got, depth, normals, params, Camera.orthographic(),
                     None, "clamp")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("samples", [1, 2, 1024])
def test_samples_1_and_1024(backend: Backend, reference: Backend, method: str,
                            samples: int) -> None:
    depth, normals, _ = fur_surface((20, 24), s=10.0)
    params = SSAOParams(method=method, samples=samples, radius=5.0, seed=11)
    got = backend.ssao(depth, normals, params)
    assert_ao_agrees(backend, reference, got, depth, normals, params, Camera.orthographic(),
                     None, "clamp")
    same_bits(got, backend.ssao(depth, normals, params))
    if method == "hemisphere" and samples == 1:
        # one sample: A is 1 − w with w in [0, 1]
        assert np.all(np.isfinite(got))
    assert MAX_SAMPLES >= 1024


@pytest.mark.parametrize("method", METHODS)
def test_all_masked_and_none_masked(backend: Backend, method: str) -> None:
    depth, normals, h = fur_surface((18, 21), s=12.0)
    params = SSAOParams(method=method, samples=16, radius=5.0)
    every = np.ones(depth.shape, dtype=bool)
    # every pixel masked: no surface anywhere; depth and normals there may be anything finite
    junk_n = np.zeros_like(normals)
    junk_d = np.zeros_like(depth)
    ao = backend.ssao(junk_d, junk_n, params, mask=every)
    np.testing.assert_array_equal(ao, 1.0)
    bg = (0.2, 0.4, 0.6)
    out = backend.composite(np.ones((*depth.shape, 3), np.float32), ao, junk_n,
                            PhongComposite(background=bg), mask=every)
    np.testing.assert_allclose(out, np.broadcast_to(bg, out.shape), atol=1e-6)
    # no pixel masked: an all-False mask is the same as no mask, bit for bit
    none = np.zeros(depth.shape, dtype=bool)
    same_bits(backend.ssao(depth, normals, params, mask=none),
              backend.ssao(depth, normals, params))


@pytest.mark.parametrize("camera", ["orthographic", "perspective"])
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("far", [0.0, -5.0, 1e30, float(np.finfo(np.float32).max)])
def test_masked_background_depth_is_never_sampled_into_nan(
        backend: Backend, reference: Backend, method: str, camera: str, far: float) -> None:
    # G-buffers often store 0, a negative or FLT_MAX where there is no surface; neighbours
    # sample those depths, and A must stay finite and in [0, 1]
    depth, normals, _ = fur_surface((20, 26), s=6.0)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[:, 18:] = True
    mask[:4] = True
    depth = depth.copy()
    depth[mask] = np.float32(far)
    normals = normals.copy()
    normals[mask] = 0.0
    cam = Camera.orthographic() if camera == "orthographic" else \
        Camera.perspective(40.0, 40.0, 13.0, 10.0)
    params = SSAOParams(method=method, samples=24, radius=4.0)
    got = backend.ssao(depth, normals, params, camera=cam, mask=mask)
    check_ao(got, mask)
    if far <= 1e30:
        ref = reference.ssao(depth, normals, params, camera=cam, mask=mask)
        check_ao(ref, mask)


#: Zero-depth perspective cases run in one child process per backend and estimator: a crash
#: there cannot take the test session down, and the child names each case before it runs it.
CHILD = """
import json, sys
import numpy as np
from furao import Camera, SSAOParams, backends
name, method, path = sys.argv[1:4]
cases = np.load(path)
backend = backends.get(name, "float32")
for k, (edge, far, f, radius) in enumerate(json.loads(str(cases["settings"]))):
    print(f"case {k}: edge {edge}, masked depth {far}, f {f}, R {radius}", file=sys.stderr,
          flush=True)
    a = backend.ssao(cases[f"depth{k}"], cases["normals"],
                     SSAOParams(method=method, samples=1, radius=radius, blur=0),
                     camera=Camera.perspective(f, f, 0.0, 0.0), mask=cases["mask"], edge=edge)
    print(json.dumps(np.asarray(a, np.float64).tolist()), flush=True)
"""

#: (edge, depth of the masked pixels, focal length, radius): screen radii R·f/z of 1e3 and
#: 2e8 pixels over depths 0 and -1.
ZERO_DEPTH_CASES = [(edge, far, f, radius) for edge in ("clamp", "wrap") for far in (0.0, -1.0)
                    for f, radius in ((10.0, 1.0), (1e4, 200.0))]


@pytest.mark.parametrize("method", METHODS)
def test_masked_zero_depth_perspective_in_a_child_process(
        backend: Backend, reference: Backend, tmp_path: Path, method: str) -> None:
    # masked pixels holding depth 0 (or -1) under a perspective camera, sampled from unmasked
    # ones
    mask = np.zeros((1, 33), bool)
    mask[0, [5, 8, 10, 11, 12, 13, 18, 23, 27, 30, 32]] = True
    depths = [np.where(mask, far, 0.01).astype(np.float32) for _, far, _, _ in ZERO_DEPTH_CASES]
    rng = np.random.default_rng(0)
    n = rng.normal(size=(1, 33, 3))
    n[..., 2] = -np.abs(n[..., 2]) - 0.5
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[mask] = 0.0
    normals = n.astype(np.float32)
    path = tmp_path / "cases.npz"
    np.savez(path, normals=normals, mask=mask, settings=json.dumps(ZERO_DEPTH_CASES),
             **{f"depth{k}": d for k, d in enumerate(depths)})
    proc = subprocess.run([sys.executable, "-c", CHILD, backend.name, method, str(path)],
                          capture_output=True, text=True, timeout=300, check=False)
    results = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, (
        f"SSAO ({method}) on {backend.name} died (exit {proc.returncode}) at a perspective "
        f"surface whose masked pixels hold depth 0 or -1, after {len(results)} cases: "
        f"{proc.stderr.strip()[-300:]}"
    )
    assert len(results) == len(ZERO_DEPTH_CASES)
    for (edge, _, f, radius), depth, line in zip(ZERO_DEPTH_CASES, depths, results,
                                                 strict=True):
        got = np.array(json.loads(line), dtype=np.float32)
        params = SSAOParams(method=method, samples=1, radius=radius, blur=0)
        assert_ao_agrees(backend, reference, got, depth, normals, params,
                         Camera.perspective(f, f, 0.0, 0.0), mask, edge)


@pytest.mark.parametrize("method", METHODS)
def test_near_zero_huge_and_zero_length_normals(backend: Backend, method: str) -> None:
    depth, normals, _ = fur_surface((14, 19), s=8.0)
    params = SSAOParams(method=method, samples=16, radius=4.0, blur=0)
    unit = backend.ssao(depth, normals, params)
    # near-zero (but non-zero) and huge float64 normals are renormalised: the same surface
    for scale in (1e-6, 1e-11, 1e200):
        tiny = (normals.astype(np.float64) * scale)
        got = backend.ssao(depth, tiny, params)
        diff = np.abs(got.astype(np.float64) - unit)
        assert np.mean(diff <= 1e-3) >= 0.99, scale
    # below 1e-12 a normal counts as zero-length: a clear error (next) unless masked
    tiny = normals.astype(np.float64)
    tiny[5, 6] *= 1e-13
    with pytest.raises(FuraoError) as exc:
        backend.ssao(depth, tiny, params)
    assert "zero-length" in one_line(exc) and "(5, 6)" in str(exc.value)
    # zero-length normals are fine where the pixel is masked...
    mask = np.zeros(depth.shape, dtype=bool)
    mask[3, 4] = True
    zero = normals.copy()
    zero[3, 4] = 0.0
    check_ao(backend.ssao(depth, zero, params, mask=mask), mask)
    # ...and a clear error where it is not
    with pytest.raises(FuraoError) as exc:
        backend.ssao(depth, zero, params)
    msg = one_line(exc)
    assert "zero-length" in msg and "(3, 4)" in msg


# -- invalid input ----------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_a_clear_error(backend: Backend, bad: float) -> None:
    rng = np.random.default_rng(4)
    depth, normals, h = fur_surface((8, 9))
    cases: dict[str, object] = {}
    for dtype in (np.float32, np.float64):
        img = rng.random((8, 9, 3)).astype(dtype)
        img[2, 5, 1] = bad
        cases[f"lab {dtype.__name__}"] = lambda img=img: backend.lab(img, linear=False)
        cases[f"lstar {dtype.__name__}"] = lambda img=img: backend.lstar(img, linear=True)
    plane = h.copy()
    plane[2, 5] = bad
    cases["height"] = lambda: backend.height(plane)
    cases["blur"] = lambda: backend.blur(plane, 2.0)
    cases["texture_surface"] = lambda: backend.texture_surface(plane, 4.0)
    bad_depth = depth.copy()
    bad_depth[2, 5] = bad
    bad_normals = normals.copy()
    bad_normals[2, 5, 0] = bad
    cases["ssao depth"] = lambda: backend.ssao(bad_depth, normals)
    cases["ssao masked depth"] = lambda: backend.ssao(bad_depth, normals,
                                                      mask=bad_depth != bad_depth)
    cases["ssao normals"] = lambda: backend.ssao(depth, bad_normals)
    ab = np.zeros((8, 9, 2), np.float32)
    ab[2, 5, 0] = bad
    cases["albedo"] = lambda: backend.albedo(h * 100, ab)
    cases["composite"] = lambda: backend.composite(np.ones((8, 9, 3), np.float32), plane,
                                                   normals)
    for name, call in cases.items():
        with pytest.raises(FuraoError) as exc:
            call()  # type: ignore[operator]
        msg = one_line(exc)
        assert "non-finite" in msg, (name, msg)
        assert "(2, 5" in msg, (name, msg)


def test_invalid_surface_and_params_are_clear_errors(backend: Backend) -> None:
    depth, normals, _ = fur_surface((6, 7))
    neg = depth.copy()
    neg[1, 1] = 0.0
    with pytest.raises(FuraoError) as exc:
        backend.ssao(neg, normals)
    assert "depth must be > 0" in one_line(exc)
    for field, value in (("radius", float("nan")), ("radius", 0.0), ("samples", 0),
                         ("height_scale", float("inf")), ("bias", -1.0), ("power", 0.0)):
        with pytest.raises(ValueError) as exc:
            SSAOParams(**{field: value})
        assert field in one_line(exc)
    with pytest.raises(ValueError) as exc:
        backend.blur(depth, float("nan"))
    assert "sigma" in one_line(exc)


# -- float32 range at the boundary (every backend) -------------------------------------------


def _render(backend: Backend, hm: object, **kw: object) -> dict[str, np.ndarray]:
    from furao import render

    outputs = kw.pop("outputs", ("height", "normals", "ao", "composite"))
    return render(hm, backend=backend, outputs=outputs, **kw).outputs  # type: ignore[arg-type]


def test_overflowing_parameters_are_refused_before_computing(backend: Backend) -> None:
    from furao import HeightMap

    hm = HeightMap.from_sample(16, 1)
    for kw in ({"height_scale": 1e39}, {"height_scale": 2e15, "method": "sao"}):
        with pytest.raises(FuraoError, match="SSAOParams.height_scale") as exc:
            SSAOParams(samples=4, **kw)  # type: ignore[arg-type]
        one_line(exc)
    # within SSAOParams' own bounds, the relief (height scale × largest height + radius) is
    # checked against float32 before computing
    for params in (SSAOParams(samples=4, radius=1e20),
                   SSAOParams(samples=4, height_scale=9e14, radius=2e14, method="sao")):
        with pytest.raises(FuraoError) as exc:
            _render(backend, hm, ssao=params)
        assert "float32" in one_line(exc) and "height_scale" in str(exc.value)
    # the largest relief allowed stays finite on every backend, A in [0, 1]
    out = _render(backend, hm, ssao=SSAOParams(samples=4, height_scale=1e14, radius=1e14))
    for name, value in out.items():
        assert np.all(np.isfinite(value)), name
    assert 0.0 <= out["ao"].min() and out["ao"].max() <= 1.0
    # HDR input raises the height above 1: the bound follows it
    hdr = HeightMap.from_array(np.full((8, 8, 3), 1e8), linear=True)
    with pytest.raises(FuraoError, match="largest height"):
        _render(backend, hdr, ssao=SSAOParams(samples=4, height_scale=1e13))
    for value in (1e39, 3e38, 1.0001e8):
        with pytest.raises(FuraoError) as exc:
            HeightMap.from_array(np.full((8, 8, 3), value), linear=True)
        assert "1e+08" in one_line(exc) or "non-finite" in str(exc.value)


def test_sigma_light_and_phong_bounds(backend: Backend) -> None:
    from furao import HeightMap

    for sigma in (1e-200, 1e-4, 5e-4):
        with pytest.raises(FuraoError) as exc:
            HeightMap.from_sample(16, blur_sigma=sigma)
        assert "blur_sigma" in one_line(exc)
    with pytest.raises(FuraoError) as exc:
        backend.blur(np.ones((4, 4), np.float32), 1e-200)
    assert "sigma" in one_line(exc)
    # σ at the lower bound is the identity (neighbour taps exp(-5e5) = 0)
    hm = HeightMap.from_sample(16, 1, blur_sigma=1e-3)
    out = _render(backend, hm, outputs=("lstar", "lstar_blurred"))
    np.testing.assert_array_equal(out["lstar"], out["lstar_blurred"])
    # a light of huge or tiny components is the same direction, exactly normalised
    for scale in (1e200, 1e-200, 1.0):
        light = PhongComposite(light_dir=(3 * scale, 0.0, -4 * scale)).light_dir
        assert light == pytest.approx((0.6, 0.0, -0.8), rel=1e-15)
    for kw in ({"kd": 3.5e38}, {"ka": 1e4}, {"ks": 1001.0}, {"shininess": 1e-4},
               {"shininess": 1e5}, {"light_color": (1e39, 1.0, 1.0)},
               {"light_color": (2000.0, 0.0, 0.0)}, {"light_dir": (0.0, 0.0, 0.0)}):
        with pytest.raises(FuraoError) as exc:
            PhongComposite(**kw)  # type: ignore[arg-type]
        assert next(iter(kw)) in one_line(exc)
    # the largest Phong weights with the brightest HDR input stay finite
    hdr = HeightMap.from_array(np.full((8, 8, 3), 1e8, np.float32), linear=True, normalize=True)
    phong = PhongComposite(ka=1000.0, kd=1000.0, ks=1000.0, shininess=1e-3,
                           light_color=(1000.0, 1000.0, 1000.0))
    out = _render(backend, hdr, phong=phong, ssao=SSAOParams(samples=4))
    assert np.all(np.isfinite(out["composite"])) and out["composite"].max() <= 1.0
    for name, value in (("pixel_size", 1e-300), ("pixel_size", 1e300)):
        with pytest.raises(FuraoError, match=name):
            Camera.orthographic(value)


def test_big_endian_images_match_native(backend: Backend) -> None:
    from furao import HeightMap

    rng = np.random.default_rng(5)
    native = rng.integers(0, 65536, (9, 11, 3), dtype=np.uint16)
    swapped = native.astype(">u2")
    got = _render(backend, HeightMap.from_array(swapped), outputs=("lstar", "height"))
    ref = _render(backend, HeightMap.from_array(native), outputs=("lstar", "height"))
    np.testing.assert_array_equal(got["lstar"], ref["lstar"])
    lab = backend.lstar((native / 65535.0).astype(">f8"))
    np.testing.assert_allclose(lab, backend.lstar(native / 65535.0), atol=1e-4)


def test_api_misuse_names_the_argument() -> None:
    from furao import HeightMap, render

    hm = HeightMap.from_sample(16, 1)
    cases = {
        "view": lambda: render(hm, view="foo"),  # type: ignore[arg-type]
        "backend": lambda: render(hm, backend=123),  # type: ignore[arg-type]
        "outputs": lambda: render(hm, outputs=None),  # type: ignore[arg-type]
        "precision": lambda: render(hm, precision="float16"),
        "to_numpy": lambda: render(hm, to_numpy="yes"),  # type: ignore[arg-type]
        "image path": lambda: HeightMap.from_image(None),  # type: ignore[arg-type]
        "seed": lambda: HeightMap.from_sample(16, seed=1.5),  # type: ignore[arg-type]
        "size": lambda: HeightMap.from_sample("big"),  # type: ignore[arg-type]
        "max_pixels": lambda: render(hm, max_pixels=0),
        "light_dir": lambda: PhongComposite(light_dir="up"),  # type: ignore[arg-type]
        "invert": lambda: HeightMap.from_sample(16).with_options(invert="yes"),
        "ssao": lambda: render(hm, ssao={"samples": 4}),  # type: ignore[arg-type]
    }
    for name, call in cases.items():
        with pytest.raises(FuraoError) as exc:
            call()
        assert name in one_line(exc), (name, str(exc.value))

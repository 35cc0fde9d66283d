"""Property tests: every backend, every stage, against the NumPy float64 reference.

For each stage and each available backend, hypothesis draws inputs across the whole valid
domain (tests/strategies.py) and checks that the backend's float32 result equals the float64
reference within the tolerance docs/stability.md derives for that stage, and that the same
inputs (and seed) give bit-identical results when run again. Tolerances are SPEC.md's where
SPEC gives one (L*a*b*, SSAO), grown with the input's float32 condition where the input is
ill-conditioned, and otherwise first-order float32 error bounds of the stage's formula,
computed from the drawn input.

The tolerances live in tests/tolerances.py. Set FURAO_STABILITY_LOG to a file name to append
every example's worst error, its tolerance and the input that produced it, one JSON object a
line (docs/stability.md is written from such a log).
"""

from __future__ import annotations

import numpy as np
import strategies as fs
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import EPS32, assert_ao_agrees, assert_within, lab_tolerance, same_bits

from furao import Camera, PhongComposite, SSAOParams, colour
from furao.backends import Backend


def describe(a: np.ndarray, **options: object) -> str:
    """A short description of an input plane for the stability log."""
    opts = ", ".join(f"{k}={v!r}" for k, v in options.items())
    return f"(shape={a.shape}, range=[{float(a.min()):.6g}, {float(a.max()):.6g}], {opts})"


#: SSAO is where backends differ most (and a hard depth test hides a wrong bias well): its
#: property runs four times the profile's examples.
MORE = settings(max_examples=4 * settings.default.max_examples)


# -- stages 1-2: decode + CIE L*a*b* --------------------------------------------------------


@given(case=fs.images())
def test_lab_matches_reference(backend: Backend, reference: Backend, case: fs.ImageCase) -> None:
    ref = reference.lab(case.image, linear=case.linear)
    got = backend.lab(case.image, linear=case.linear)
    assert_within("lab", backend, got, ref, lab_tolerance(ref), case)
    same_bits(got, backend.lab(case.image, linear=case.linear))
    # the memory layout of the input never changes the result
    same_bits(got, backend.lab(np.ascontiguousarray(case.image), linear=case.linear))


@given(case=fs.images())
def test_lstar_matches_reference(backend: Backend, reference: Backend,
                                 case: fs.ImageCase) -> None:
    ref = reference.lstar(case.image, linear=case.linear)
    got = backend.lstar(case.image, linear=case.linear)
    assert_within("lstar", backend, got, ref, lab_tolerance(ref[..., None])[..., 0], case)
    same_bits(got, backend.lstar(case.image, linear=case.linear))
    same_bits(got, backend.lstar(np.ascontiguousarray(case.image), linear=case.linear))


# -- stage 3: height, blur, albedo ----------------------------------------------------------


@given(lstar=st.one_of(fs.planes(), fs.planes(lo=0.0, hi=1e4)), invert=st.booleans(),
       normalize=st.booleans())
def test_height_matches_reference(backend: Backend, reference: Backend, lstar: np.ndarray,
                                  invert: bool, normalize: bool) -> None:
    ref = reference.height(lstar, invert=invert, normalize=normalize)
    got = backend.height(lstar, invert=invert, normalize=normalize)
    # h = L*/100 (and 1 − h) round once or twice: a few ulps of max(|h|, 1)
    h = lstar.astype(np.float64) / 100.0
    span = 4.0 * EPS32 * max(1.0, float(np.abs(h).max()))
    tol = span
    if normalize:
        rng = float(h.max() - h.min())
        if rng > 0:
            # min–max divides the rounding of h by its range: condition max|h| / range
            tol = span / rng + 4.0 * EPS32
    assert_within("height", backend, got, ref, tol, describe(lstar, invert=invert,
                                                              normalize=normalize))
    if normalize and h.max() > h.min():
        assert np.all(got >= -tol) and np.all(got <= 1 + tol)
    same_bits(got, backend.height(lstar, invert=invert, normalize=normalize))


@given(x=st.one_of(fs.planes(max_side=48), fs.planes(max_side=200, max_pixels=2000)),
       sigma=fs.sigmas(), edge=st.sampled_from(fs.EDGES))
def test_blur_matches_reference(backend: Backend, reference: Backend, x: np.ndarray,
                                sigma: float, edge: str) -> None:
    ref = reference.blur(x, sigma, edge)
    got = backend.blur(x, sigma, edge)
    taps = 2 * int(np.ceil(3 * sigma)) + 1 if sigma > 0 else 0
    # two passes of a taps-term positive-weight sum: (2·taps + 4)·ε·max|x| (first order)
    tol = (2 * taps + 4) * EPS32 * max(float(np.abs(x).max()), 1e-30)
    assert_within("blur", backend, got, ref, tol, describe(x, sigma=sigma, edge=edge))
    same_bits(got, backend.blur(x, sigma, edge))


@given(lstar=fs.planes(max_side=48), data=st.data())
def test_albedo_matches_reference(backend: Backend, reference: Backend, lstar: np.ndarray,
                                  data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ab = (rng.uniform(-128, 128, (*lstar.shape, 2)) * data.draw(st.sampled_from([0.0, 0.1, 1.0]))
          ).astype(np.float32)
    ref = reference.albedo(lstar, ab)
    got = backend.albedo(lstar, ab)
    # f from L*, a*, b*: a few ulps of |f| ~ 1; cubing triples it; the XYZ→RGB matrix sums
    # |M|·|XYZ| (row sums of |M| <= 5.1): bound by 64·ε·(1 + max|XYZ|), channel-wise
    fy = (lstar.astype(np.float64) + 16) / 116
    f = np.stack([fy + ab[..., 0] / 500.0, fy, fy - ab[..., 1] / 200.0], axis=-1)
    xyz = np.abs(colour.lab_f_inverse(f)) * colour.WHITE_XYZ
    tol = 64.0 * EPS32 * (1.0 + np.abs(f).max(axis=-1, keepdims=True) ** 3
                          + xyz.sum(axis=-1, keepdims=True)) * 5.1
    assert_within("albedo", backend, got, ref, tol, (lstar.shape, float(lstar.min()),
                                                     float(lstar.max())))
    assert np.all(got >= 0.0)
    same_bits(got, backend.albedo(lstar, ab))


# -- stage 4: surfaces ----------------------------------------------------------------------


@given(h=fs.height_fields(max_side=64, max_pixels=64 * 64),
       s=st.one_of(st.just(0.0), fs.log_floats(1e-3, 1e5)), edge=st.sampled_from(fs.EDGES))
def test_texture_surface_matches_reference(backend: Backend, reference: Backend,
                                           h: np.ndarray, s: float, edge: str) -> None:
    ref_d, ref_n = reference.texture_surface(h, s, edge)
    got_d, got_n = backend.texture_surface(h, s, edge)
    case = (h.shape, s, edge)
    # depth (1 + s) − s·h: two roundings of magnitude 1 + s, plus z0 rounded to float32
    assert_within("texture_surface.depth", backend, got_d, ref_d, 4 * EPS32 * (1 + s), case)
    # normals: the slope s·∂h is exact to a few ulps relative, and normalising is stable
    assert_within("texture_surface.normals", backend, got_n, ref_n, 16 * EPS32, case)
    d2, n2 = backend.texture_surface(h, s, edge)
    same_bits(got_d, d2)
    same_bits(got_n, n2)


@given(surf=fs.surfaces(), h=st.floats(0.0, 1.0), s=st.one_of(st.just(0.0),
                                                               fs.log_floats(1e-3, 1e3)))
def test_displace_matches_reference(backend: Backend, reference: Backend, surf: fs.SurfaceCase,
                                    h: float, s: float) -> None:
    height = np.full(surf.depth.shape, h, dtype=np.float32)
    height.ravel()[:: 3] = 0.0
    mask = None if surf.mask is None else surf.mask.astype(np.uint8)
    if mask is not None and not mask.any():
        mask = None

    def run(b: Backend) -> np.ndarray:
        impl = b.impl
        dt = b.dtype
        args = [impl.to_device(np.ascontiguousarray(a, dtype=dt))
                for a in (surf.depth, surf.normals, height)]
        out = impl.displace(*args, None if mask is None else impl.to_device(mask),
                            height_scale=s)
        return impl.to_numpy(out)

    ref = run(reference)
    got = run(backend)
    tol = 4 * EPS32 * (np.abs(surf.depth.astype(np.float64)) + s)
    assert_within("displace", backend, got, ref, tol, (surf, h, s))
    same_bits(got, run(backend))


@given(tex=fs.planes(max_side=24, lo=0.0, hi=1.0), channels=st.sampled_from([0, 1, 3, 4]),
       shape=fs.shapes(max_side=32), scale=fs.log_floats(0.1, 8.0), data=st.data())
def test_sample_uv_matches_reference(backend: Backend, reference: Backend, tex: np.ndarray,
                                     channels: int, shape: tuple[int, int], scale: float,
                                     data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    texture = tex if channels == 0 else np.repeat(tex[..., None], channels, axis=2) * \
        rng.random(channels).astype(np.float32)
    uv = rng.uniform(-1.0, 2.0, (*shape, 2)).astype(np.float32)
    mask = data.draw(fs.masks(shape))
    ref = reference.sample_uv(texture, uv, mask, uv_scale=scale)
    got = backend.sample_uv(texture, uv, mask, uv_scale=scale)
    ht, wt = tex.shape
    # texel coordinates |x| <= 2·scale·W + 1 carry ε·|x| of error, times the steepest
    # texel-to-texel step (<= max|texture|), plus the blend's own rounding
    reach = 2.0 * scale * max(ht, wt) + 2.0
    tol = 8 * EPS32 * (1.0 + reach) * max(float(np.abs(texture).max()), 1e-30)
    assert_within("sample_uv", backend, got, ref, tol,
                  describe(texture, channels=channels, out=shape, uv_scale=scale))
    same_bits(got, backend.sample_uv(texture, uv, mask, uv_scale=scale))


# -- stage 5: SSAO and the denoise ----------------------------------------------------------


@MORE
@given(surf=fs.surfaces(), params=fs.ssao_params())
def test_ssao_matches_reference(backend: Backend, reference: Backend, surf: fs.SurfaceCase,
                                params: SSAOParams) -> None:
    got = run_ssao(backend, surf, params)
    same_bits(got, run_ssao(backend, surf, params))
    assert_ao_agrees(backend, reference, got, surf.depth, surf.normals, params, surf.camera,
                     surf.mask, surf.edge, (surf, params))


def run_ssao(b: Backend, surf: fs.SurfaceCase, params: SSAOParams) -> np.ndarray:
    return b.ssao(surf.depth, surf.normals, params, camera=surf.camera, mask=surf.mask,
                  edge=surf.edge)


@given(shape=fs.shapes(max_side=48), size=st.integers(2, 64), data=st.data())
def test_denoise_matches_reference(backend: Backend, reference: Backend,
                                   shape: tuple[int, int], size: int,
                                   data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ao = rng.random(shape).astype(np.float32)
    mask = data.draw(fs.masks(shape))
    m = None if mask is None or not mask.any() else mask.astype(np.uint8)

    def run(b: Backend) -> np.ndarray:
        impl = b.impl
        dev = impl.to_device(np.ascontiguousarray(ao, dtype=b.dtype))
        return impl.to_numpy(impl.denoise(dev, None if m is None else impl.to_device(m), size))

    ref = run(reference)
    got = run(backend)
    assert_within("denoise", backend, got, ref, (2 * size * size + 4) * EPS32,
                  (shape, size, None if m is None else int(m.sum())))
    assert got.min() >= 0.0 and got.max() <= 1.0
    same_bits(got, run(backend))


# -- stage 6: composite ---------------------------------------------------------------------


@given(surf=fs.surfaces(), phong=fs.phongs(), data=st.data())
def test_composite_matches_reference(backend: Backend, reference: Backend,
                                     surf: fs.SurfaceCase, phong: PhongComposite,
                                     data: st.DataObject) -> None:
    shape = surf.depth.shape
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    albedo = (rng.random((*shape, 3)) * data.draw(st.sampled_from([1.0, 4.0]))
              ).astype(np.float32)
    ao = rng.random(shape).astype(np.float32)
    depth = np.abs(surf.depth) + np.float32(1.0)
    normals = surf.normals.copy()
    if surf.mask is None:
        normals[np.linalg.norm(normals, axis=-1) == 0] = (0.0, 0.0, -1.0)
    else:
        normals[(np.linalg.norm(normals, axis=-1) == 0) & ~surf.mask] = (0.0, 0.0, -1.0)
    args = (albedo, ao, normals, phong, surf.camera, depth, surf.mask)
    ref = reference.composite(*args)
    got = backend.composite(*args)
    # linear colour carries a few ulps of its size; specular r^s moves by s·Δr (s >= 1) or
    # Δr^s (s < 1, Hölder); sRGB encoding has slope <= 12.92
    light = max(phong.light_color)
    base = 16 * EPS32 * 4.0 * light * (phong.ka + phong.kd) * float(albedo.max())
    dr = 64 * EPS32
    spec = phong.ks * light * (phong.shininess * dr if phong.shininess >= 1 else
                               dr ** phong.shininess)
    tol = np.full(shape, 12.92 * (base + spec) + 1e-6)
    if phong.ks > 0:
        # the specular term is gated on N·L > 0: a hard switch at the terminator
        n = normals.astype(np.float64)
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
        n_dot_l = n @ np.asarray(phong.light_dir)
        tol[np.abs(n_dot_l) <= 64 * EPS32] = np.inf
    assert_within("composite", backend, got, ref, tol[..., None], (surf, phong))
    assert np.all((got >= 0.0) & (got <= 1.0))
    same_bits(got, backend.composite(*args))


@given(data=st.data())
def test_camera_strategy_is_valid(data: st.DataObject) -> None:
    # the strategies themselves: every camera they draw is accepted and projects finitely
    cam = data.draw(fs.cameras((7, 9)))
    assert isinstance(cam, Camera)
    assert np.isfinite([cam.fx, cam.fy, cam.cx, cam.cy, cam.pixel_size]).all()

"""The oracle shared by the property and extreme-case suites: how far a float32 backend may
lie from the NumPy float64 reference, stage by stage (docs/stability.md explains each bound).

SPEC.md's tolerances (L*a*b* 1e-3; SAO |ΔA| <= 1e-3; the hemisphere's 99.5 % / mean 1e-4) hold
on well-conditioned input. Where an input makes the stage's formula ill-conditioned in float32
(depths far larger than the SSAO radius, HDR L* in the thousands, a min–max over a tiny
range), the bound grows with the condition, computed from the input: first-order float32
rounding bounds of the stage's formula, never a fit to observed errors.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
from hypothesis import target
from hypothesis.control import currently_in_test_context

from furao import SSAOParams
from furao.backends import Backend
from furao.backends.numpy_backend import tangent_frame
from furao.sampling import TILE, samples_for

EPS32 = float(np.finfo(np.float32).eps)


def record(stage: str, backend: Backend, err: float, tol: float, case: object) -> None:
    """Steer hypothesis toward the worst case and (with FURAO_STABILITY_LOG) log it."""
    if currently_in_test_context():
        target(err / max(tol, 1e-300), label=stage)
    path = os.environ.get("FURAO_STABILITY_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps({"stage": stage, "backend": backend.name, "err": err,
                                "tol": tol, "case": repr(case)}) + "\n")


def assert_within(stage: str, backend: Backend, got: np.ndarray, ref: np.ndarray,
                  tol: np.ndarray | float, case: object) -> None:
    """|got − ref| <= tol elementwise (tol may be an array), and got finite."""
    got = np.asarray(got, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    assert got.shape == ref.shape, f"{stage}: shape {got.shape} != {ref.shape}"
    assert np.all(np.isfinite(got)), f"{stage}: non-finite output on {backend.name}"
    if not got.size:
        return
    err = np.abs(got - ref)
    flat_tol = np.broadcast_to(tol, err.shape).ravel()
    ratio = err.ravel() / np.maximum(flat_tol, 1e-300)
    worst = int(np.argmax(ratio))
    record(stage, backend, float(err.ravel()[worst]), float(flat_tol[worst]), case)
    assert np.all(err <= tol), (
        f"{stage} on {backend.name}: |Δ| = {err.ravel()[worst]:.3g} > tol "
        f"{flat_tol[worst]:.3g} at {np.unravel_index(worst, err.shape)} "
        f"(got {got.ravel()[worst]!r}, reference {ref.ravel()[worst]!r})"
    )


def same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Bit-identical arrays (repeat runs, layouts)."""
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes(), "repeated run is not bit-identical"


def lab_tolerance(ref: np.ndarray) -> np.ndarray:
    """SPEC: 1e-3 on L*, a*, b*; HDR input (L* > 100) relative: 1e-3 · L*/100 (~8 ulps)."""
    return 1e-3 * np.maximum(1.0, np.abs(ref[..., :1]) / 100.0)


# -- SSAO ---------------------------------------------------------------------------------


def _slope_and_reach(depth: np.ndarray, camera: object, radius: float) -> tuple[float, float]:
    d = depth.astype(np.float64)
    h, w = d.shape
    slope = 0.0
    # the steepest step between neighbouring texels, the wrap seam included
    if w > 1:
        slope = max(slope, float(np.abs(np.diff(d, axis=1, append=d[:, :1])).max()))
    if h > 1:
        slope = max(slope, float(np.abs(np.diff(d, axis=0, append=d[:1])).max()))
    if camera.is_perspective:  # type: ignore[attr-defined]
        zmin = max(float(np.abs(d).min()), camera.near)  # type: ignore[attr-defined]
        reach = (w + h + abs(camera.cx) + abs(camera.cy)  # type: ignore[attr-defined]
                 + radius * max(camera.fx, camera.fy) / zmin)  # type: ignore[attr-defined]
    else:
        reach = w + h + radius / camera.pixel_size  # type: ignore[attr-defined]
    return slope, reach


def position_error(depth: np.ndarray, camera: object, radius: float) -> float:
    """η: a float32 bound on the error of a view-space position or sample difference.

    Positions carry a few ulps of their magnitude |P|; the depth looked up at a sample moves
    by the depth slope times the rounding of the sample's screen position (its reach in
    pixels), and under perspective a depth error moves x and y too, by |x|/z.
    """
    d = depth.astype(np.float64)
    h, w = d.shape
    zmax = float(np.abs(d).max())
    slope, reach = _slope_and_reach(depth, camera, radius)
    if camera.is_perspective:  # type: ignore[attr-defined]
        f = min(camera.fx, camera.fy)  # type: ignore[attr-defined]
        zmin = max(float(np.abs(d).min()), camera.near)  # type: ignore[attr-defined]
        # |x|/z over every pixel and every sample (up to R·f/z pixels away)
        spread = 1.0 + (w + h + abs(camera.cx) + abs(camera.cy)) / f \
            + radius / zmin  # type: ignore[attr-defined]
        return 8.0 * EPS32 * (zmax * spread + radius + slope * reach * spread)
    pmax = zmax + (w + h) * camera.pixel_size + radius  # type: ignore[attr-defined]
    return 8.0 * EPS32 * (pmax + slope * reach)


#: SAO's sensitivity to the error η of a sample difference v, in units of intensity·5·η/R²:
#: (1 − vv/R²)³ moves by <= 6η/R and max((vn − β)/(vv + 0.01R²), 0) (itself <= 5/R) by
#: <= 1100η/R² in the worst case (|v| ~ 0.2R); the typical spiral sample sits at |v| >~ 0.3R,
#: where the sum of both is <= 50η/R². The per-sample errors also average over N.
SAO_SENSITIVITY = 50.0


def sao_tolerance(depth: np.ndarray, camera: object, params: SSAOParams) -> float:
    """SPEC's 1e-3 plus the float32 conditioning of SAO at this input.

    With η the position error (:func:`position_error`) and R the radius, A moves by about
    intensity·5·:data:`SAO_SENSITIVITY`·η/R². The power p then scales that by max(1, p)
    (p >= 1) or is Hölder (|a^p − b^p| <= |a − b|^p for p < 1).
    """
    eta = position_error(depth, camera, params.radius)
    raw = 1e-3 + params.intensity * 5.0 * SAO_SENSITIVITY * eta / params.radius**2
    raw = min(raw, 1.0)
    return raw * params.power if params.power >= 1.0 else raw**params.power


def _hemisphere_reach(depth: np.ndarray, normals: np.ndarray, camera: object,
                      params: SSAOParams) -> float:
    """The farthest (in pixels) any hemisphere sample in front of the near plane projects.

    Under perspective a sample near the camera plane projects far off-screen, where the
    float32 rounding of its screen position is large; this evaluates SPEC's sample positions
    and projection in float64 to bound it.
    """
    h, w = depth.shape
    cam = camera
    samples = samples_for(params)
    ys, xs = np.mgrid[0:h, 0:w]
    z = depth.astype(np.float64).ravel()
    n = normals.astype(np.float64).reshape(-1, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    n[np.linalg.norm(normals.reshape(-1, 3), axis=-1) == 0] = (0.0, 0.0, -1.0)
    px = (xs.ravel() + 0.5 - cam.cx) * z / cam.fx  # type: ignore[attr-defined]
    py = (ys.ravel() + 0.5 - cam.cy) * z / cam.fy  # type: ignore[attr-defined]
    rot = samples.rotation[ys.ravel() % TILE, xs.ravel() % TILE]
    t, bvec = tangent_frame(n, rot)
    reach = float(w + h)
    for kx, ky, kz in samples.offsets:
        s = np.stack([px, py, z], axis=-1) + (t * kx + bvec * ky + n * kz) * params.radius
        front = s[:, 2] > cam.near  # type: ignore[attr-defined]
        if front.any():
            sz = s[front, 2]
            u = cam.fx * s[front, 0] / sz + cam.cx  # type: ignore[attr-defined]
            v = cam.fy * s[front, 1] / sz + cam.cy  # type: ignore[attr-defined]
            # S_z = P_z + R·(…) cancels near the camera plane: its relative error is
            # ε·(|P| + R)/S_z, not ε, and the screen position inherits it
            amplify = 1.0 + (np.abs(z[front]) + np.abs(px[front]) + np.abs(py[front])
                             + params.radius) / sz
            reach = max(reach, float(((np.abs(u) + np.abs(v)) * amplify).max()))
    return reach


def hemisphere_slack(depth: np.ndarray, camera: object, params: SSAOParams,
                     normals: np.ndarray | None = None) -> float:
    """δ: how far float32 may move a hemisphere sample across its depth threshold.

    S_z and the looked-up z_s carry a few ulps of max|Z| + R each, plus the depth slope
    times the rounding of the projected screen position (its reach in pixels; under
    perspective, from the actual samples when ``normals`` are given).
    """
    slope, reach = _slope_and_reach(depth, camera, params.radius)
    if normals is not None and camera.is_perspective:  # type: ignore[attr-defined]
        reach = max(reach, _hemisphere_reach(depth, normals, camera, params))
    zmax = float(np.abs(depth.astype(np.float64)).max())
    return 64.0 * EPS32 * (zmax + params.radius + slope * reach)


def with_bias(params: SSAOParams, bias: float) -> SSAOParams:
    """``params`` with another bias; the reference accepts a negative one (a bracket end)."""
    out = replace(params, bias=max(bias, 0.0))
    object.__setattr__(out, "bias", bias)
    return out


def with_near(camera: object, near: float) -> object:
    """``camera`` with another near plane; the reference accepts any (a bracket end)."""
    out = replace(camera)  # type: ignore[type-var]
    object.__setattr__(out, "near", near)
    return out


def check_ao(ao: np.ndarray, mask: np.ndarray | None) -> None:
    """A finite, in [0, 1], exactly 1 on masked pixels."""
    assert np.all(np.isfinite(ao)), "A is not finite"
    assert ao.min() >= 0.0 and ao.max() <= 1.0, f"A outside [0, 1]: [{ao.min()}, {ao.max()}]"
    if mask is not None:
        assert np.all(ao[mask] == 1.0), "masked pixels must have A = 1"


def assert_ao_agrees(backend: Backend, reference: Backend, got: np.ndarray,
                     depth: np.ndarray, normals: np.ndarray, params: SSAOParams,
                     camera: object, mask: np.ndarray | None, edge: str,
                     case: object = None) -> None:
    """A float32 backend's A against the float64 reference, per SPEC and the conditioning.

    "sao": |ΔA| <= :func:`sao_tolerance` on every pixel. "hemisphere" (a hard depth test):
    moving the bias (and a perspective camera's near plane) by ±δ (:func:`hemisphere_slack`)
    gives the reference's lowest and highest A (occlusion is monotone in both and the
    denoise is a positive average), and the
    backend must lie between them, within SPEC's 1e-3 plus the weight's slope; pixels whose
    two bounds agree (no sample within δ of its threshold) must match to that tolerance
    outright; and where few pixels are ambiguous, SPEC's 99.5 % / mean 1e-4 criterion holds.
    """
    def ref_at(p: SSAOParams) -> np.ndarray:
        return reference.ssao(depth, normals, p, camera=camera, mask=mask, edge=edge)

    # relative lengths, as the backend resolved them
    params = params.in_pixels(depth.shape[1], depth.shape[0],
                              perspective=camera.is_perspective)  # type: ignore[attr-defined]

    check_ao(got, mask)
    ref = ref_at(params)
    case = (depth.shape, params, camera, edge) if case is None else case
    if params.method == "sao":
        assert_within("ssao.sao", backend, got, ref, sao_tolerance(depth, camera, params), case)
        return
    if params.method == "horizon":
        assert_horizon_agrees(backend, got, ref, horizon_tolerance(depth, camera, params), case)
        return
    slack = hemisphere_slack(depth, camera, params, normals)
    # the perspective near-plane cut (S_z > near) is a second hard threshold, monotone the
    # same way: bracket it by ±δ too
    cam_lo, cam_hi = camera, camera
    if camera.is_perspective:  # type: ignore[attr-defined]
        cam_lo = with_near(camera, camera.near - slack)  # type: ignore[attr-defined]
        cam_hi = with_near(camera, camera.near + slack)  # type: ignore[attr-defined]
    with np.errstate(all="ignore"):
        ref_lo = reference.ssao(depth, normals, with_bias(params, params.bias - slack),
                                camera=cam_lo, mask=mask, edge=edge)
        ref_hi = reference.ssao(depth, normals, with_bias(params, params.bias + slack),
                                camera=cam_hi, mask=mask, edge=edge)
    # the weight smoothstep(R/|ΔZ|) is continuous with slope <= 1.5/R per unit of ΔZ
    tol = 1e-3 + 1.5 * slack / params.radius
    miss = np.maximum(ref_lo - tol - got, got - ref_hi - tol)
    record("ssao.hemisphere.any", backend, float(np.abs(got - ref).max()), tol, case)
    assert miss.max() <= 0.0, (
        f"hemisphere A on {backend.name} leaves the float32 bracket by {miss.max():.3g} at "
        f"{np.unravel_index(int(np.argmax(miss)), miss.shape)}"
    )
    sure = ref_hi - ref_lo <= 1e-12
    assert_within("ssao.hemisphere", backend, got[sure], ref[sure], tol, case)
    if got.size >= 400 and np.mean(~sure) <= 0.001:
        diff = np.abs(got.astype(np.float64) - ref)
        assert np.mean(diff <= 1e-3) >= 0.995, "SPEC: |ΔA| <= 1e-3 on 99.5 % of pixels"
        assert diff.mean() <= 1e-4, "SPEC: mean |ΔA| <= 1e-4"


def horizon_tolerance(depth: np.ndarray, camera: object, params: SSAOParams) -> float:
    """SPEC's 1e-3 plus the float32 conditioning of the horizon estimator at this input.

    A tap's cosine (w·V)/|w| moves by about η/|w| for a position error η
    (:func:`position_error`); the nearest tap sits at |w| >= R·o_min/M (o_min: the smallest
    step offset of the tile), and A moves by at most about as much as one cosine.
    """
    eta = position_error(depth, camera, params.radius)
    offsets = samples_for(params).step_offset
    o_min = float(np.min(offsets)) if offsets is not None else 1.0
    return min(1.0, 1e-3 + 16.0 * eta * params.steps / (params.radius * o_min))


def assert_horizon_agrees(backend: Backend, got: np.ndarray, ref: np.ndarray, tol: float,
                          case: object) -> None:
    """SPEC's "horizon" tolerance: its |w| <= R cut is a hard step, so |ΔA| <= ``tol``
    (1e-3 where float32 is well conditioned, see :func:`horizon_tolerance`) on at least
    99.5 % of pixels (on a small image: all but one) and mean |ΔA| <= 1e-4 (plus the
    conditioning, and on a small image what the one pixel may carry)."""
    diff = np.abs(got.astype(np.float64) - ref)
    record("ssao.horizon", backend, float(np.quantile(diff, 0.995)), tol, case)
    allowed = max(1, int(0.005 * diff.size))
    beyond = int(np.sum(diff > tol))
    assert beyond <= allowed, (
        f"horizon A on {backend.name}: {beyond} of {diff.size} pixels beyond {tol:.3g} "
        f"(max {diff.max():.3g}), {allowed} allowed; case {case}")
    mean_tol = 1e-4 + (tol - 1e-3) + (1.0 / diff.size if diff.size < 400 else 0.0)
    assert diff.mean() <= mean_tol, (
        f"horizon A on {backend.name}: mean |ΔA| {diff.mean():.3g} > {mean_tol:.3g}; "
        f"case {case}")


def assert_spec_agrees(got: np.ndarray, want: np.ndarray, method: str) -> None:
    """SPEC's agreement between backends, float32: SAO |ΔA| <= 1e-3 everywhere; hemisphere
    |ΔA| <= 1e-3 on at least 99.5 % of pixels and mean |ΔA| <= 1e-4."""
    diff = np.abs(np.asarray(got, dtype=np.float64) - want)
    if method == "sao":
        assert diff.max() <= 1e-3
    else:
        assert np.mean(diff <= 1e-3) >= 0.995
        assert diff.mean() <= 1e-4

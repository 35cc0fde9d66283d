"""Ray-marched reference ambient occlusion of the texture view (SPEC "Reference AO").

The displaced surface of the texture view (orthographic, 1 px per unit: depth
Z = z0 − s·h, normals from central differences, as SPEC stage 4) is the ground truth that
SSAO approximates. From each pixel's surface point (raised by ``bias`` along its normal N;
SPEC: bias 0, the rays start on the surface), M cosine-weighted rays over the hemisphere of N
are marched through the height field in steps of at most ``step`` (SPEC: <= 0.1 px), with a
last, exact test at distance R; a ray is blocked when a point of it lies behind the surface
(its z is larger than the bilinear depth below it). A_ref = 1 − blocked / M.

The rays of a pixel are a stratified set (a jittered √M × √M grid when M is a square, a Latin
hypercube otherwise) with a per-pixel random shift (Cranley–Patterson rotation), and each ray
starts its march at a random fraction of a step. Everything is drawn from
``numpy.random.default_rng(seed)`` per pixel, so the result does not depend on the chunking.
This is plain float64 NumPy, vectorised over (pixels × rays) in chunks.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .params import check_choice, check_int, check_real

__all__ = ["reference_ao", "texture_surface"]

#: Golden-ratio conjugate: ray j's start jitter is frac(shift + j·φ).
_PHI = (math.sqrt(5.0) - 1.0) / 2.0


def _address(i: np.ndarray, size: int, edge: str) -> np.ndarray:
    return np.clip(i, 0, size - 1) if edge == "clamp" else np.mod(i, size)


def texture_surface(height: np.ndarray, height_scale: float,
                    edge: str = "clamp") -> tuple[np.ndarray, np.ndarray]:
    """Depth z0 − s·h (z0 = 1 + s) and unit normals normalize(−s·∂h/∂x, −s·∂h/∂y, −1), float64."""
    h = np.asarray(height, dtype=np.float64)
    rows, cols = h.shape
    s = float(height_scale)
    xs, ys = np.arange(cols), np.arange(rows)
    dhdx = (h[:, _address(xs + 1, cols, edge)] - h[:, _address(xs - 1, cols, edge)]) / 2.0
    dhdy = (h[_address(ys + 1, rows, edge), :] - h[_address(ys - 1, rows, edge), :]) / 2.0
    n = np.stack([-s * dhdx, -s * dhdy, -np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (1.0 + s) - s * h, n


def _unit_square(rays: int, rng: np.random.Generator) -> np.ndarray:
    """A stratified set of ``rays`` points in [0, 1)² (jittered grid or Latin hypercube)."""
    side = math.isqrt(rays)
    if side * side == rays:
        i, j = np.divmod(np.arange(rays), side)
        jitter = rng.random((rays, 2))
        return np.stack([(i + jitter[:, 0]) / side, (j + jitter[:, 1]) / side], axis=1)
    u = (rng.permutation(rays) + rng.random(rays)) / rays
    v = (rng.permutation(rays) + rng.random(rays)) / rays
    return np.stack([u, v], axis=1)


def _frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal tangent T and bitangent B for unit normals n (..., 3)."""
    helper = np.zeros_like(n)
    use_x = np.abs(n[..., 0]) < 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 1] = 1.0
    t = helper - n * np.sum(helper * n, axis=-1, keepdims=True)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return t, np.cross(n, t)


def reference_ao(height: np.ndarray, *, height_scale: float, radius: float, bias: float = 0.0,
                 rays: int = 1024, step: float = 0.1, edge: str = "clamp",
                 region: tuple[int, int, int, int] | None = None, seed: int = 0,
                 chunk: int = 1 << 20,
                 progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Ray-marched obscurance A_ref in [0, 1] of the texture view of ``height`` (H, W).

    Lengths are pixels: ``height_scale`` s (relief of h = 1), ``radius`` R (march length),
    ``bias`` (start offset along N), ``step`` (march step; the last point is at R exactly).
    ``region`` = (y0, y1, x0, x1)
    evaluates only that crop (the rays still see the whole height field under ``edge``).
    ``chunk`` bounds pixels × rays per vectorised batch; ``progress(n)`` is called with the
    number of pixels finished after each batch. Returns (y1 − y0, x1 − x0) float64.
    """
    s = check_real("reference_ao", "height_scale", height_scale, lo=0.0)
    r = check_real("reference_ao", "radius", radius, lo=0.0, lo_open=True)
    b = check_real("reference_ao", "bias", bias, lo=0.0)
    step = check_real("reference_ao", "step", step, lo=0.0, lo_open=True)
    m = check_int("reference_ao", "rays", rays, lo=1, hi=1 << 20)
    check_choice("reference_ao", "edge", edge, ("clamp", "wrap"))
    depth, normals = texture_surface(height, s, edge)
    rows, cols = depth.shape
    y0, y1, x0, x1 = (0, rows, 0, cols) if region is None else region
    if not (0 <= y0 < y1 <= rows and 0 <= x0 < x1 <= cols):
        raise ValueError(f"reference_ao.region = {region!r} is out of range for {rows}×{cols}")

    rng = np.random.default_rng(seed)
    square = _unit_square(m, rng)                        # (M, 2), shared by every pixel
    ys, xs = np.mgrid[y0:y1, x0:x1]
    ys, xs = ys.ravel(), xs.ravel()
    count = ys.size
    shifts = rng.random((count, 3))                      # per pixel: (u, v) shift, t jitter
    steps = max(1, math.ceil(r / step)) + 1  # the last one is clamped to R: the exact test
    flat = depth.ravel()
    out = np.empty(count)
    per_batch = max(1, chunk // m)
    ray_phase = np.arange(m) * _PHI

    for start in range(0, count, per_batch):
        sl = slice(start, min(start + per_batch, count))
        py, px = ys[sl], xs[sl]
        n = normals[py, px]                              # (K, 3)
        t_axis, b_axis = _frame(n)
        uv = np.mod(square[None, :, :] + shifts[sl, None, :2], 1.0)   # (K, M, 2)
        rad = np.sqrt(uv[..., 0])
        phi = 2.0 * math.pi * uv[..., 1]
        lx, ly = rad * np.cos(phi), rad * np.sin(phi)
        lz = np.sqrt(np.maximum(0.0, 1.0 - uv[..., 0]))
        d = (lx[..., None] * t_axis[:, None, :] + ly[..., None] * b_axis[:, None, :]
             + lz[..., None] * n[:, None, :])            # (K, M, 3)
        origin = np.stack([px + 0.5, py + 0.5, flat[py * cols + px]], axis=-1) + b * n
        jitter = 1.0 - np.mod(shifts[sl, None, 2] + ray_phase[None, :], 1.0)  # (0, 1]
        # march only the rays not yet blocked, as flat arrays
        ox = np.broadcast_to(origin[:, None, 0], jitter.shape).ravel()
        oy = np.broadcast_to(origin[:, None, 1], jitter.shape).ravel()
        oz = np.broadcast_to(origin[:, None, 2], jitter.shape).ravel()
        dx, dy, dz = (d[..., k].ravel() for k in range(3))
        jit = jitter.ravel()
        alive = np.arange(jit.size)
        blocked = np.zeros(jit.size, dtype=bool)
        for k in range(steps):
            if alive.size == 0:
                break
            t = np.minimum((k + jit) * step, r)
            qx, qy, qz = ox + t * dx, oy + t * dy, oz + t * dz
            fx, fy = qx - 0.5, qy - 0.5
            ix, iy = np.floor(fx), np.floor(fy)
            wx, wy = fx - ix, fy - iy
            ix_i, iy_i = ix.astype(np.int64), iy.astype(np.int64)
            xa, xb = _address(ix_i, cols, edge), _address(ix_i + 1, cols, edge)
            ya, yb = _address(iy_i, rows, edge) * cols, _address(iy_i + 1, rows, edge) * cols
            top = flat[ya + xa] * (1.0 - wx) + flat[ya + xb] * wx
            bottom = flat[yb + xa] * (1.0 - wx) + flat[yb + xb] * wx
            hit = qz > top * (1.0 - wy) + bottom * wy
            blocked[alive[hit]] = True
            keep = ~hit & (t < r)  # a ray that reached R unblocked is open
            if not keep.all():
                alive = alive[keep]
                ox, oy, oz, dx, dy, dz, jit = (a[keep] for a in (ox, oy, oz, dx, dy, dz, jit))
        out[sl] = 1.0 - blocked.reshape(-1, m).sum(axis=1) / m
        if progress is not None:
            progress(sl.stop - sl.start)
    return out.reshape(y1 - y0, x1 - x0)

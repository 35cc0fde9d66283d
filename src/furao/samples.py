"""The built-in procedural fur: a deterministic photo-like texture that knows its true height.

Strands are curved tubes laid along a smooth flow field; each lies at its own depth in the
coat and arches along its length, so the coat's height is the top of the strand pile. The
"photo" is each strand's albedo (a palette with agouti banding toward the tip) lit by the
strand's own height (deep fur is darker, the assumption the paper relies on) and a soft key
light, so L* predicts height well but not perfectly: the per-strand albedo is the error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import colour
from .params import check_int

#: Strand albedos (linear RGB): cream, ginger, tawny, brown, dark brown.
PALETTE = np.array(
    [[0.62, 0.48, 0.30], [0.55, 0.27, 0.08], [0.40, 0.24, 0.10], [0.22, 0.12, 0.05],
     [0.09, 0.055, 0.03]],
    dtype=np.float64,
)
PALETTE_WEIGHTS = np.array([0.15, 0.4, 0.3, 0.1, 0.05])
#: Segments per strand polyline.
SEGMENTS = 6


@dataclass(frozen=True)
class FurSample:
    """A procedural fur texture."""

    image: np.ndarray
    """sRGB uint8 (H, W, 3): the 'photo'."""
    height: np.ndarray
    """True height of the coat, float32 (H, W) in [0, 1] (1 = top of the fur)."""
    albedo: np.ndarray
    """Unshaded strand colour, linear float32 (H, W, 3)."""
    direction: np.ndarray
    """True strand angle of the top strand, float32 (H, W) radians in [0, π), counter-
    clockwise on screen (the :mod:`furao.direction` convention); NaN on the undercoat."""


def _segment_distance(px: np.ndarray, py: np.ndarray, a: np.ndarray,
                      b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points to segment a→b and the parameter t in [0, 1] of the closest point."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = max(dx * dx + dy * dy, 1e-12)
    t = np.clip(((px - a[0]) * dx + (py - a[1]) * dy) / length2, 0.0, 1.0)
    ex, ey = px - (a[0] + t * dx), py - (a[1] + t * dy)
    return np.sqrt(ex * ex + ey * ey), t


def fur(size: int | tuple[int, int] = 512, seed: int = 0, *,
        density: float = 1.0) -> FurSample:
    """Make the procedural fur of ``size`` (an int for a square, or (width, height)) pixels.

    ``density`` scales the number of strands (1.0 ≈ fully covered coat). Deterministic in
    (size, seed, density); tileable (strands wrap around the edges).
    """
    width, height = (size, size) if isinstance(size, int) else size
    width = check_int("fur", "width", width, lo=8, hi=16384)
    height = check_int("fur", "height", height, lo=8, hi=16384)
    rng = np.random.default_rng(seed)
    scale = min(width, height)
    strand_len = np.clip(0.11 * scale, 12.0, 90.0)
    strand_width = np.clip(0.0045 * scale, 1.1, 3.5)
    count = int(density * 2.2 * width * height / (strand_len * strand_width))

    # smooth flow field: a base direction with two slow waves
    phase = rng.random(4) * 2 * math.pi
    base_angle = rng.uniform(0.8, 1.3)

    def flow(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (base_angle + 0.35 * np.sin(2 * math.pi * x / width * 2 + phase[0])
                + 0.25 * np.sin(2 * math.pi * y / height * 3 + phase[1])
                + 0.15 * np.sin(2 * math.pi * (x / width + y / height) * 5 + phase[2]))

    top = np.full((height, width), -1.0)
    albedo = np.empty((height, width, 3))
    # undercoat: low, dark, softly varying
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    under = 0.06 + 0.04 * np.sin(2 * math.pi * xx / width * 7 + phase[3]) * \
        np.sin(2 * math.pi * yy / height * 5)
    top[:] = under
    albedo[:] = PALETTE[4] * 0.8
    strand_angle = np.full((height, width), np.nan)

    roots = rng.random((count, 2)) * (width, height)
    layers = rng.random(count)
    lengths = strand_len * rng.uniform(0.6, 1.3, count)
    widths = strand_width * rng.uniform(0.7, 1.3, count)
    bends = rng.normal(0.0, 0.25, count)
    jitter = rng.normal(0.0, 0.12, count)
    shade = rng.choice(len(PALETTE), size=count, p=PALETTE_WEIGHTS)
    tint = rng.uniform(0.9, 1.1, count)
    angles = flow(roots[:, 0], roots[:, 1]) + jitter

    order = np.argsort(layers)  # paint bottom strands first; the z-test keeps the top
    t_curve = np.linspace(0.0, 1.0, SEGMENTS + 1)
    for i in order:
        (x0, y0), ang, length, w = roots[i], angles[i], lengths[i], widths[i]
        direction = np.array([math.cos(ang), math.sin(ang)])
        normal = np.array([-direction[1], direction[0]])
        # quadratic bend: offset ∝ t(1 − t) along the normal
        pts = (np.array([x0, y0])[None, :] + np.outer(t_curve, direction) * length
               + np.outer(4 * t_curve * (1 - t_curve), normal) * bends[i] * length)
        lo = np.floor(pts.min(axis=0) - w - 1).astype(int)
        hi = np.ceil(pts.max(axis=0) + w + 1).astype(int)
        bx = np.arange(lo[0], hi[0] + 1)
        by = np.arange(lo[1], hi[1] + 1)
        gx, gy = np.meshgrid(bx + 0.5, by + 0.5)
        dist = np.full(gx.shape, np.inf)
        along = np.zeros(gx.shape)
        for k in range(SEGMENTS):
            d, t = _segment_distance(gx, gy, pts[k], pts[k + 1])
            closer = d < dist
            dist = np.where(closer, d, dist)
            along = np.where(closer, (k + t) / SEGMENTS, along)
        inside = dist < w
        if not inside.any():
            continue
        cross = np.sqrt(np.clip(1.0 - (dist / w) ** 2, 0.0, 1.0))
        z = 0.12 + 0.62 * layers[i] + 0.16 * 4 * along * (1 - along) + 0.10 * cross
        wy = np.mod(by, height)[:, None]
        wx = np.mod(bx, width)[None, :]
        wy, wx = np.broadcast_arrays(wy, wx)
        sel = inside & (z > top[wy, wx])
        if not sel.any():
            continue
        ty, tx = wy[sel], wx[sel]
        top[ty, tx] = z[sel]
        band = 1.0 + 0.55 * np.clip((along[sel] - 0.65) / 0.35, 0.0, 1.0)  # agouti tip
        albedo[ty, tx] = np.clip(PALETTE[shade[i]] * tint[i] * band[:, None], 0.0, 1.0)
        # the curve's tangent at the painted point (rows point down: y up is −row)
        slope = 4.0 * (1.0 - 2.0 * along[sel]) * bends[i]
        tan_x = direction[0] + normal[0] * slope
        tan_y = direction[1] + normal[1] * slope
        strand_angle[ty, tx] = np.mod(np.arctan2(-tan_y, tan_x), math.pi)

    h = (top - top.min()) / max(top.max() - top.min(), 1e-12)
    # the 'photo': deep fur is darker (occlusion), plus a soft key light from the height slope
    gy_, gx_ = np.gradient(h * 8.0)
    lambert = np.clip(0.75 + 0.25 * (-0.5 * gx_ - 0.6 * gy_) / np.sqrt(1 + gx_**2 + gy_**2),
                      0.0, 1.0)
    lit = albedo * ((0.04 + 0.96 * h ** 1.6) * lambert)[..., None] * 1.5
    image = np.rint(np.clip(colour.srgb_encode(np.clip(lit, 0.0, 1.0)), 0.0, 1.0) * 255)
    return FurSample(image=image.astype(np.uint8), height=h.astype(np.float32),
                     albedo=albedo.astype(np.float32),
                     direction=strand_angle.astype(np.float32))


@dataclass(frozen=True)
class LitFur:
    """The built-in fur photographed under a known, uneven illumination (de-shading tests)."""

    image: np.ndarray
    """sRGB uint8 (H, W, 3): the fur's photo times ``illumination``."""
    illumination: np.ndarray
    """The illumination baked in, float64 (H, W): a left-to-right gradient times a soft
    shadow."""
    fur: FurSample
    """The fur without it (its ``albedo`` is the truth a de-shading recovers)."""


def lit_fur(size: int | tuple[int, int] = 512, seed: int = 0, *, gradient: float = 0.9,
            shadow: float = 0.6) -> LitFur:
    """:func:`fur` under illumination (0.55 + ``gradient``·x/W) · (1 − ``shadow``·g) with g a
    Gaussian blob (σ = 0.15 of the height) at (0.35 W, 0.6 H): the linear photo is multiplied
    by it and encoded to 8 bits again."""
    sample = fur(size, seed)
    h, w = sample.height.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    u, v = (xs + 0.5) / w, (ys + 0.5) / h
    blob = np.exp(-((u - 0.35) ** 2 * (w / h) ** 2 + (v - 0.6) ** 2) / (2 * 0.15**2))
    illum = (0.55 + gradient * u) * (1.0 - shadow * blob)
    linear = colour.srgb_decode(sample.image.astype(np.float64) / 255.0) * illum[..., None]
    image = np.rint(np.clip(colour.srgb_encode(np.clip(linear, 0.0, 1.0)), 0.0, 1.0) * 255)
    return LitFur(image=image.astype(np.uint8), illumination=illum, fur=sample)

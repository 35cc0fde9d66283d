"""Alpha = 0 pixels of a texture: holes with no surface that never touch their neighbours.

A pixel whose alpha is 0 carries no fur; its RGB is whatever the file stored (white, black,
garbage). So that this RGB never reaches a neighbour, :func:`furao.render` does three things,
through the Backend API only (so every backend gets them without kernel changes):

- L* of a hole is replaced by the normalised convolution of the surrounding fur,
  blur(L*·c) / blur(c) with c = 1 on fur and σ = :data:`FILL_SIGMA` (the mean L* of the fur
  where no fur is in reach). This value is a weighted mean of fur pixels, so the min–max of
  ``normalize`` and the central-difference normals of the pixels at a hole's rim see a smooth
  continuation of the fur instead of the hidden RGB.
- The de-shading blur is the normalised convolution itself: holes are left out of every
  fur pixel's average (instead of counting as fur).
- In the texture view, holes get a far depth, so SSAO samples landing in a hole see open sky
  (no occlusion); the hole pixels themselves get A = 1 and the composite's ``background``.

Each costs one download and one upload of an H×W plane, only when the image has holes.
"""

from __future__ import annotations

import numpy as np

from .backends.base import ComputeBackend as Impl
from .backends.base import DeviceArray
from .sampling import gaussian_weights

#: σ (pixels) of the continuation that fills holes in L*.
FILL_SIGMA = 1.5


def _blur_parts(impl: Impl, values: np.ndarray, cover: np.ndarray, weights: np.ndarray,
                edge: str) -> tuple[np.ndarray, np.ndarray]:
    """(blur(values·cover), blur(cover)) on the backend, as float64 host arrays."""
    dt = impl.dtype
    num = impl.blur(impl.to_device(np.ascontiguousarray(values * cover, dtype=dt)), weights,
                    edge)
    den = impl.blur(impl.to_device(np.ascontiguousarray(cover, dtype=dt)), weights, edge)
    return (impl.to_numpy(num).astype(np.float64), impl.to_numpy(den).astype(np.float64))


def fill_holes(impl: Impl, plane: DeviceArray, mask: np.ndarray, edge: str) -> DeviceArray:
    """``plane`` (H, W) with every masked pixel replaced by the continuation of the fur."""
    values = impl.to_numpy(plane).astype(np.float64)
    cover = (mask == 0).astype(np.float64)
    if not cover.any():
        return plane
    num, den = _blur_parts(impl, values, cover, gaussian_weights(FILL_SIGMA), edge)
    fallback = float(values[cover > 0].mean())
    with np.errstate(divide="ignore", invalid="ignore"):
        fill = np.where(den > 1e-6, num / den, fallback)
    holes = mask != 0
    values[holes] = fill[holes]
    return impl.to_device(np.ascontiguousarray(values, dtype=impl.dtype))


def masked_blur(impl: Impl, plane: DeviceArray, mask: np.ndarray, weights: np.ndarray,
                edge: str) -> DeviceArray:
    """The separable blur of ``plane`` over fur pixels only: blur(x·c) / blur(c).

    Fur pixels always have blur(c) >= the centre tap squared > 0; holes far from any fur keep
    their (filled) value.
    """
    values = impl.to_numpy(plane).astype(np.float64)
    cover = (mask == 0).astype(np.float64)
    num, den = _blur_parts(impl, values, cover, weights, edge)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where((den > 0) & ((cover > 0) | (den > 1e-6)), num / den, values)
    return impl.to_device(np.ascontiguousarray(out, dtype=impl.dtype))


def hole_depth(fur_depth: np.ndarray, radius: float) -> float:
    """A depth behind every sample of the fur: 4·(max |z| over the fur + R + 1), so at least
    R beyond the deepest fur pixel whatever the heights' range (HDR input, invert)."""
    deepest = float(np.max(np.abs(fur_depth))) if fur_depth.size else 0.0
    return 4.0 * (deepest + radius + 1.0)


def open_holes(impl: Impl, depth: DeviceArray, mask: np.ndarray, radius: float) -> DeviceArray:
    """``depth`` with every masked pixel set behind every sample of radius ``radius`` (see
    :func:`hole_depth`), so that nothing there occludes."""
    host = impl.to_numpy(depth)
    holes = mask != 0
    host[holes] = hole_depth(host[~holes], radius)
    return impl.to_device(np.ascontiguousarray(host, dtype=impl.dtype))

"""Make a non-tileable photo tileable: hide its wrap-around seams before every other stage.

Method, per axis (columns, then rows): the image ``A`` and its copy ``B`` shifted by half a
tile are blended with a weight ``w`` that is 1 (all ``A``) away from the wrap seam and falls
smoothly to 0 (all ``B``) at it, over a band of ``feather`` × half the tile on each side.
``B``'s own seam lies at the centre, where ``w = 1``, so neither seam survives; across the
wrap seam the result holds ``B``'s neighbouring centre pixels, as continuous as any interior
line. The middle of the image is the photo itself.

A plain linear blend of two unrelated textures washes out their contrast (the variance
halves where ``w = 0.5``, a visible grey band on fur). The blend here keeps the variance:
``m + (w·(A − m) + (1 − w)·(B − m)) / sqrt(w² + (1 − w)²)`` with ``m`` the image mean per
channel (the histogram-preserving blend of Heitz and Neyret, 2018), so the band has the
photo's contrast. Values are clipped to each channel's range and keep the input dtype.
"""

from __future__ import annotations

import numpy as np

from .params import check_real
from .validation import as_image


def _seam_weight(n: int, feather: float) -> np.ndarray:
    """Weight of the unshifted image along an axis of n pixels: 0 at the wrap seam, 1 from
    feather·n/2 px away, smoothstep between."""
    distance = np.minimum(np.arange(n), n - 1 - np.arange(n)).astype(np.float64)
    band = max(feather * n / 2.0, 1.0)
    t = np.clip(distance / band, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _blend_axis(image: np.ndarray, axis: int, feather: float, mean: np.ndarray) -> np.ndarray:
    n = image.shape[axis]
    if n < 2:
        return image
    shifted = np.roll(image, -(n // 2), axis=axis)
    w = _seam_weight(n, feather)
    w = w[:, None, None] if axis == 0 else w[None, :, None]
    norm = np.sqrt(w * w + (1.0 - w) ** 2)
    return mean + (w * (image - mean) + (1.0 - w) * (shifted - mean)) / norm


def make_tileable(image: np.ndarray, feather: float = 0.5) -> np.ndarray:
    """A copy of an (H, W) or (H, W, C) image whose wrap-around seams are invisible.

    ``feather`` in (0, 1]: the blend band on each side of a seam as a fraction of half the
    tile (1 blends the whole image, 0.5 a quarter tile on each side). Keeps the dtype.
    """
    feather = check_real("make_tileable", "feather", feather, lo=0.0, hi=1.0, lo_open=True)
    src = np.asarray(image)
    grey = src.ndim == 2
    checked = as_image(src)
    data = checked.astype(np.float64)
    mean = data.mean(axis=(0, 1), keepdims=True)
    lo = data.min(axis=(0, 1), keepdims=True)
    hi = data.max(axis=(0, 1), keepdims=True)
    out = _blend_axis(_blend_axis(data, 1, feather, mean), 0, feather, mean)
    out = np.clip(out, lo, hi)
    if checked.dtype.kind in "ui":
        out = np.rint(out)
    result = out.astype(checked.dtype)
    return result[..., 0] if grey else result


def seam_difference(image: np.ndarray) -> dict[str, float]:
    """Mean absolute difference across the wrap seams and across interior lines.

    Returns ``seam_x`` (last column against the first), ``seam_y`` (last row against the
    first), and ``interior_x`` / ``interior_y``: the median over every interior pair of
    neighbouring columns / rows of their mean absolute difference. Values in the image's
    units.
    """
    data = as_image(np.asarray(image)).astype(np.float64)
    cols = np.abs(np.diff(data, axis=1)).mean(axis=(0, 2))
    rows = np.abs(np.diff(data, axis=0)).mean(axis=(1, 2))
    return {
        "seam_x": float(np.abs(data[:, -1] - data[:, 0]).mean()),
        "seam_y": float(np.abs(data[-1] - data[0]).mean()),
        "interior_x": float(np.median(cols)) if cols.size else 0.0,
        "interior_y": float(np.median(rows)) if rows.size else 0.0,
    }

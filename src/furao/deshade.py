"""De-shading: remove the illumination baked into the photo from the albedo (and height).

Two methods (``HeightMap.deshade``):

* ``"blur"`` (the paper's): albedo = Lab(Gaussian(L*, σ = ``blur_sigma``), a*, b*). It keeps
  the photo's illumination and removes the strands' own colour detail with the shading.
* ``"retinex"``: multi-scale Retinex in the log domain (Land & McCann 1971; Jobson, Rahman
  & Woodell 1997, equal weights). The illumination is the low-frequency part of the photo's
  luminance, log I = mean over σ in (s/4, s, 4s) of G_σ ∗ log Y, with s =
  ``illumination_sigma`` px, less its mean (I has geometric mean 1, so the exposure is
  kept); the albedo is the photo's linear RGB divided by I (strand-scale detail is kept,
  gradients and soft shadows go), and the height is L*(min(Y/I, 1))/100.

The Gaussian runs on the render's backend (its separable blur); the log, exp and division
are float64 on the host, so every backend gets the same numbers up to the blur's precision.
Y is floored at :data:`Y_FLOOR` before the log (black pixels have no illumination to tell).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import colour
from .params import EDGES, MAX_SIGMA, check_choice, check_sigma
from .sampling import gaussian_weights
from .validation import as_plane

if TYPE_CHECKING:
    from .backends.base import Backend, DeviceArray

#: The de-shading methods.
DESHADES: tuple[str, ...] = ("blur", "retinex")
#: Smallest luminance Y taken into the log (about L* 0.9).
Y_FLOOR = 1e-3
#: The multi-scale Retinex scales, as multiples of ``illumination_sigma``.
SCALES = (0.25, 1.0, 4.0)


def luminance(lstar: np.ndarray) -> np.ndarray:
    """CIE Y (relative, white = 1) of L* (float64)."""
    return colour.lab_f_inverse((np.asarray(lstar, dtype=np.float64) + 16.0) / 116.0)


def illumination(lstar: np.ndarray, sigma: float, edge: str,
                 be: Backend | None = None) -> np.ndarray:
    """The multi-scale Retinex illumination I (H, W) float64 of an L* plane, geometric mean 1.

    ``be``: the backend whose blur smooths log Y (default NumPy float64).
    """
    from . import backends

    sigma = check_sigma("illumination", "sigma", sigma, zero=False)
    check_choice("illumination", "edge", edge, EDGES)
    lstar = as_plane("lstar", lstar, np.dtype(np.float64))
    return _illumination(lstar, sigma, edge,
                         backends.get("numpy", "float64") if be is None else be)


def _illumination(lstar: np.ndarray, sigma: float, edge: str, be: Backend) -> np.ndarray:
    """:func:`illumination` of checked arguments (the pipeline's, checked by HeightMap)."""
    log_y = np.log(np.maximum(luminance(lstar), Y_FLOOR))
    dev = be.impl.to_device(log_y.astype(be.dtype))
    smooth = np.zeros_like(log_y)
    for scale in SCALES:
        blurred = be.impl.blur(dev, gaussian_weights(min(sigma * scale, MAX_SIGMA)), edge)
        smooth += np.asarray(be.impl.to_numpy(blurred), dtype=np.float64)
    smooth /= len(SCALES)
    return np.exp(smooth - smooth.mean())


def deshaded_lstar(lstar: np.ndarray, illum: np.ndarray) -> np.ndarray:
    """L* of the de-shaded luminance min(Y/I, 1) (float64)."""
    y = np.minimum(luminance(lstar) / illum, 1.0)
    return colour.lstar_from_y(y)


def retinex_albedo(lstar: np.ndarray, ab: np.ndarray, illum: np.ndarray) -> np.ndarray:
    """Linear RGB albedo (H, W, 3) float64: the photo Lab(L*, a*, b*) divided by I."""
    lab = np.concatenate([np.asarray(lstar, dtype=np.float64)[..., None],
                          np.asarray(ab, dtype=np.float64)], axis=-1)
    rgb = colour.lab_to_rgb_linear(lab)
    return np.maximum(rgb / illum[..., None], 0.0)


def retinex_on(be: Backend, lstar: DeviceArray, sigma: float,
               edge: str) -> tuple[np.ndarray, DeviceArray]:
    """(illumination I on the host, de-shaded L* on ``be``'s device) of a device L* plane;
    ``sigma`` and ``edge`` as checked by :class:`furao.HeightMap`."""
    host_lstar = np.asarray(be.impl.to_numpy(lstar), dtype=np.float64)
    illum = _illumination(host_lstar, sigma, edge, be)
    return illum, be.impl.to_device(deshaded_lstar(host_lstar, illum).astype(be.dtype))


def retinex_albedo_on(be: Backend, lstar: DeviceArray, ab: DeviceArray,
                      illum: np.ndarray) -> DeviceArray:
    """The Retinex albedo (H, W, 3) on ``be``'s device."""
    albedo = retinex_albedo(be.impl.to_numpy(lstar), be.impl.to_numpy(ab), illum)
    return be.impl.to_device(albedo.astype(be.dtype))

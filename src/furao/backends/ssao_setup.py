"""The host-side preparation of SSAO (SPEC stage 5) that every GPU backend shares.

One place computes what the kernels take besides the surface: the estimator constants in the
normalised v/R form (1/R, β/R, SAO's intensity·5/(N·R)), the (N, 4) sample table in the
layout a kernel reads, and the margins (in pixels) that bound how far a tap lands from its
pixel, which size the tiles of the tiled kernels. Constants are computed in float64 and cast
once to the working dtype, so that a float32 kernel sees the value the NumPy backend rounds
to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..params import Camera, SSAOParams
from ..sampling import SampleSet

#: Sample-table layouts (``sample_rows``): "alpha_sq_w" (kx, ky, kz, 0; SAO ax, ay, α, α²,
#: the Warp kernels) and "xy_sq_z" (kx, ky, kz, 0; SAO ax, ay, ax² + ay², 0, the OpenCL
#: tiles). α² and ax² + ay² agree to rounding; each kernel keeps the one it was proven with.
TableLayout = Literal["alpha_sq_w", "xy_sq_z"]
#: Pixels added to a tap's reach for the bilinear footprint (two texels either way).
FOOTPRINT_MARGIN = 2


@dataclass(frozen=True)
class SSAOConstants:
    """The scalar inputs of an SSAO launch, in the working dtype (``dtype``).

    ``inv_r`` = 1/R and ``bias_r`` = β/R (SAO works on v/R, so no R² appears, which would
    overflow for huge R); ``scale`` = SAO's intensity·5/(N·R), as float32(intensity·5/N)
    times ``inv_r`` in the working dtype. Values beyond the dtype's range are ±inf on
    purpose (params bound R and β; the kernels handle the limits).
    """

    radius: float
    bias: float
    intensity: float
    power: float
    inv_r: float
    bias_r: float
    scale: float


def constants(params: SSAOParams, count: int, dtype: np.dtype | type = np.float32
              ) -> SSAOConstants:
    """The :class:`SSAOConstants` of ``params`` with ``count`` samples, cast to ``dtype``."""
    real = np.dtype(dtype).type
    with np.errstate(over="ignore", divide="ignore"):
        inv_r = real(1.0 / params.radius)
        bias_r = real(params.bias / params.radius)
        scale = real(params.intensity * 5.0 / count) * inv_r
    return SSAOConstants(radius=params.radius, bias=params.bias, intensity=params.intensity,
                         power=params.power, inv_r=float(inv_r), bias_r=float(bias_r),
                         scale=float(scale))


def sample_rows(samples: SampleSet, layout: TableLayout, dtype: np.dtype | type = np.float32
                ) -> np.ndarray:
    """A sample set as (N, 4) rows in ``dtype``, in the ``layout`` its kernel reads."""
    rows = np.zeros((samples.count, 4), dtype=np.float64)
    rows[:, :3] = samples.offsets
    if samples.method == "sao":
        if layout == "alpha_sq_w":
            rows[:, 3] = samples.offsets[:, 2] ** 2
        else:
            rows[:, 2] = np.sum(samples.offsets[:, :2] ** 2, axis=1)
    return rows.astype(dtype, copy=False)


def screen_radius_reach(camera: Camera, params: SSAOParams) -> int:
    """Pixels that bound any tap's distance from its pixel for any sample set of ``params``
    (R in pixels, rounded up) plus the bilinear footprint: the margin of tiles compiled for a
    fixed list of aprons. Orthographic cameras only."""
    return math.ceil(params.radius / camera.pixel_size) + FOOTPRINT_MARGIN


def tap_reach(camera: Camera, params: SSAOParams, samples: SampleSet) -> float:
    """Pixels that bound how far a tap of ``samples`` lands from its pixel (orthographic
    cameras), plus the bilinear footprint, rounded up; inf where R/pixel is not finite."""
    if samples.method == "sao":
        longest = float(np.max(samples.offsets[:, 2]))  # α ≤ 1
    else:
        longest = float(np.max(np.linalg.norm(samples.offsets, axis=1)))
    reach = params.radius * longest / camera.pixel_size * (1.0 + 1e-6)
    return float(math.ceil(reach) + FOOTPRINT_MARGIN) if math.isfinite(reach) else math.inf


def border_margin(camera: Camera, params: SSAOParams, samples: SampleSet,
                  shape: tuple[int, int]) -> int:
    """Pixels from the border within which a tap may leave the image (the kernels address
    those pixels' taps with the edge mode): the tap reach, at most h + w; h + w for
    perspective cameras (no pixel is interior)."""
    h, w = shape
    if camera.is_perspective:
        return w + h
    return int(min(tap_reach(camera, params, samples), w + h))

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
        inv_r = real(1.0 / float(params.radius))
        bias_r = real(params.bias / float(params.radius))
        scale = real(params.intensity * 5.0 / count) * inv_r
    return SSAOConstants(radius=float(params.radius), bias=params.bias, intensity=params.intensity,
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
    return math.ceil(float(params.radius) / camera.pixel_size) + FOOTPRINT_MARGIN


def tap_reach(camera: Camera, params: SSAOParams, samples: SampleSet) -> float:
    """Pixels that bound how far a tap of ``samples`` lands from its pixel (orthographic
    cameras), plus the bilinear footprint, rounded up; inf where R/pixel is not finite."""
    if samples.method == "sao":
        longest = float(np.max(samples.offsets[:, 2]))  # α ≤ 1
    else:
        longest = float(np.max(np.linalg.norm(samples.offsets, axis=1)))
    reach = float(params.radius) * longest / camera.pixel_size * (1.0 + 1e-6)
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


# -- the horizon estimator's jitter-class kernels (orthographic cameras) ----------------------

#: The margin (pixels) of the column-class planes may be at most this many times the image's
#: longer side; longer reaches use the plain horizon kernel.
CLASS_PAD_LIMIT = 1


def class_margin(camera: Camera, params: SSAOParams) -> int:
    """The column-class planes' margin (pixels, a multiple of 4) that holds every tap of the
    orthographic horizon class kernels: the screen radius plus the bilinear cell."""
    reach = float(params.radius) / camera.pixel_size
    return 4 * math.ceil((math.ceil(reach) + 2) / 4)


def class_kernel_applies(camera: Camera, params: SSAOParams, shape: tuple[int, int]) -> str:
    """Why the horizon class kernels cannot take this launch, or "" where they can."""
    if camera.is_perspective:
        return "perspective camera"
    if not float(params.radius) >= camera.pixel_size:  # taps that may round onto the pixel itself
        return "screen radius below a pixel"
    if class_margin(camera, params) > CLASS_PAD_LIMIT * max(shape):
        return "taps reach beyond the image's size"
    return ""


@dataclass(frozen=True)
class ClassPlanes:
    """Geometry of the depth split into its four column classes, with a margin.

    Plane q, row j, entry m holds the depth texel (addr(j − pad), addr(4m + q − pad)), so the
    pixels x ≡ q (mod 4) of a row are consecutive entries. ``blocks`` groups of ``lanes``
    class pixels cover a row's ⌈w/4⌉ entries of a class; the planes are (4, hp, wq)."""

    pad: int
    blocks: int
    lanes: int
    wq: int
    hp: int


def class_planes(camera: Camera, params: SSAOParams, shape: tuple[int, int], lanes: int,
                 align: int = 1) -> ClassPlanes:
    """The :class:`ClassPlanes` of an (h, w) depth for ``lanes`` class pixels a thread, with
    the block count rounded up to a multiple of ``align`` (whole warps of one class)."""
    h, w = shape
    pad = class_margin(camera, params)
    blocks = math.ceil(math.ceil(w / 4) / lanes)
    blocks = math.ceil(blocks / align) * align
    return ClassPlanes(pad, blocks, lanes, blocks * lanes + pad // 2 + 2, h + 2 * pad)


def class_taps(params: SSAOParams, camera: Camera, samples: SampleSet
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The orthographic horizon taps of each tile entry e, float64: their screen offsets
    (16, S, M, 4) as (δx, δy, −δx, −δy) (side +1 then −1, δ = t_j·d_k), per e and step j
    (R² − |w_xy|², 1/|w_xy|) (16, M, 2), and per e and slice k the direction d_k (16, S, 2)."""
    assert samples.step_offset is not None, "not a horizon sample set"
    s, m = samples.count, params.steps
    rot = samples.rotation.reshape(16, 1, 2)
    base = samples.offsets[:, :2].reshape(1, s, 2)
    dirs = np.stack([base[..., 0] * rot[..., 0] - base[..., 1] * rot[..., 1],
                     base[..., 1] * rot[..., 0] + base[..., 0] * rot[..., 1]], axis=-1)
    radius = float(params.radius)
    screen_r = radius / camera.pixel_size
    t = screen_r * (np.arange(m).reshape(1, m) + samples.step_offset.reshape(16, 1)) / m
    delta = t[:, None, :, None] * dirs[:, :, None, :]  # (16, S, M, 2)
    dist = t * camera.pixel_size
    with np.errstate(divide="ignore"):
        steps = np.stack([radius ** 2 - dist ** 2, 1.0 / dist], axis=-1)
    return np.concatenate([delta, -delta], axis=-1), steps, dirs


def class_tables(params: SSAOParams, camera: Camera, samples: SampleSet, planes: ClassPlanes
                 ) -> tuple[np.ndarray, ...]:
    """The horizon class kernels' tap tables for ``planes``, float64 math: per tile entry e,
    slice k and step j the taps' cell offsets (16, S, M, 4) int32 and bilinear weights
    (16, S, M, 4); per e and j (R² − |w_xy|², 1/|w_xy|) (16, M, 2); per e and k the
    direction d_k (16, S, 2) (:func:`class_taps`).

    A cell offset counts, from the entry of the thread's first pixel in row y of plane 0, the
    first texel of the tap's bilinear cell and the texel right of it (in another class
    plane), side +1 then −1; its row below is ``wq`` further.
    """
    pad, wq, hp = planes.pad, planes.wq, planes.hp
    taps, steps, dirs = class_taps(params, camera, samples)
    cells = np.floor(taps)
    # column of the cell's first texel, counted from the first pixel's padded column minus cx
    cx = (np.arange(16) % 4).reshape(16, 1, 1, 1)
    col = cells[..., 0::2].astype(np.int64) + cx + pad
    row = cells[..., 1::2].astype(np.int64) + pad
    first = ((col % 4) * hp + row) * wq + col // 4
    right = (((col + 1) % 4) * hp + row) * wq + (col + 1) // 4
    offsets = np.stack([first[..., 0], right[..., 0], first[..., 1], right[..., 1]], axis=-1)
    return offsets.astype(np.int32), taps - cells, steps, dirs

"""The horizon AO estimator (SPEC stage 5, "horizon") on OpenCL: the launchers of
``kernels/horizon.cl`` and ``kernels/horizon_classes.cl`` (the kernel is chosen in
:meth:`SSAOLaunchers.ssao_choice`).

Two kernels:

- ``horizon_classes`` (the default of the CPU shape with an orthographic camera, e.g. the
  texture view): VW pixels of one jitter class (x ≡ c mod 4, so every tap has the same
  offset from each of them) per work-item, read from the depth split into its four column
  classes with a margin of the taps' reach (``pad_planes``): each tap is four contiguous
  vector loads with scalar bilinear weights, and no square root.
- ``horizon`` (the plain kernel: perspective cameras, the GPU shape, and reaches too long to
  pad): VW horizontally adjacent pixels per work-item on the CPU shape (explicit vector
  types: PoCL does not vectorise a kernel with a tap loop itself), one on the GPU shape
  (global size rounded up to work-groups, with the bounds test of common.cl's IN_RANGE),
  over the depth's small padded copy (common.cl's ``pad``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyopencl.array as cla

from ...params import Camera, SSAOParams
from ...sampling import SampleSet

#: CPU shape: the work-group of the tap-loop kernels (the global SSAO kernel, both horizon
#: kernels), the same for every image so that PoCL compiles each kernel once (it specialises
#: a kernel for each work-group size it is launched with, about 0.4–0.7 s each, which made a
#: new image size cost more than the SSAO itself); global sizes are rounded up to it and the
#: kernels return for work-items past the image. (The straight-line kernels keep PoCL's own
#: choice: a fixed group made ``pad_planes`` about 3 ms slower at Full HD.)
CPU_TAP_GROUP = (64, 1)

#: ``horizon_classes``: the margin (pixels) of the padded planes may be at most this many
#: times the image's longer side; longer reaches use the plain kernel.
CLASS_PAD_LIMIT = 1


def class_margin(camera: Camera, params: SSAOParams) -> int:
    """The padded planes' margin (pixels, a multiple of 4) that holds every tap of the
    orthographic ``horizon_classes`` kernel: its screen radius plus the bilinear cell."""
    reach = params.radius / camera.pixel_size
    return 4 * math.ceil((math.ceil(reach) + 2) / 4)

if TYPE_CHECKING:
    from .ssao import SSAOChoice, SSAOLaunchers


def class_tables(params: SSAOParams, camera: Camera, samples: SampleSet, pad: int, wq: int,
                 hp: int) -> tuple[np.ndarray, ...]:
    """The ``horizon_classes`` kernel's tap tables for planes of margin ``pad``, row length
    ``wq`` and height ``hp`` (see the kernel's comment): per tile entry e, slice k and step j
    the taps' cell offsets (16, S, M, 4) int32 and bilinear weights (16, S, M, 4); per e and
    j (R² − |w_xy|², 1/|w_xy|) (16, M, 2); per e and k the direction d_k (16, S, 2)."""
    assert samples.step_offset is not None, "not a horizon sample set"
    s, m = samples.count, params.steps
    rot = samples.rotation.reshape(16, 1, 2)
    base = samples.offsets[:, :2].reshape(1, s, 2)
    dirs = np.stack([base[..., 0] * rot[..., 0] - base[..., 1] * rot[..., 1],
                     base[..., 1] * rot[..., 0] + base[..., 0] * rot[..., 1]], axis=-1)
    screen_r = params.radius / camera.pixel_size
    t = screen_r * (np.arange(m).reshape(1, m) + samples.step_offset.reshape(16, 1)) / m
    delta = t[:, None, :, None] * dirs[:, :, None, :]  # (16, S, M, 2)
    taps = np.concatenate([delta, -delta], axis=-1)  # (δx, δy, −δx, −δy)
    cells = np.floor(taps)
    dist = t * camera.pixel_size
    with np.errstate(divide="ignore"):
        steps = np.stack([params.radius ** 2 - dist ** 2, 1.0 / dist], axis=-1)
    # column of the cell's first texel, counted from lane 0's pixel's padded column minus cx
    cx = (np.arange(16) % 4).reshape(16, 1, 1, 1)
    col = cells[..., 0::2].astype(np.int64) + cx + pad
    row = cells[..., 1::2].astype(np.int64) + pad
    first = ((col % 4) * hp + row) * wq + col // 4
    right = (((col + 1) % 4) * hp + row) * wq + (col + 1) // 4
    offsets = np.stack([first[..., 0], right[..., 0], first[..., 1], right[..., 1]], axis=-1)
    return offsets.astype(np.int32), taps - cells, steps, dirs


def ssao_horizon(be: SSAOLaunchers, choice: SSAOChoice, depth: cla.Array, normals: cla.Array,
                 mask: cla.Array | None, camera: Camera, params: SSAOParams,
                 samples: SampleSet, edge: str) -> cla.Array:
    """Raw horizon A (H, W) on ``be``; masked pixels get 1."""
    assert samples.step_offset is not None, "not a horizon sample set"
    h, w = depth.shape
    vw = choice.vw
    defines = be._ssao_defines(camera, params, mask is not None, edge, vw)
    key = ("horizon", samples.offsets.tobytes(), samples.rotation.tobytes(),
           samples.step_offset.tobytes())
    slices = be._table(("slices", *key), samples.offsets[:, :2])
    rotation = be._table(("rotation", *key), samples.rotation)
    step_offset = be._table(("step_offset", *key), samples.step_offset)
    r, i = be._r, be._i
    out = be._empty((h, w))
    if choice.name == "horizon-classes":
        pad = class_margin(camera, params)
        blocks = math.ceil(math.ceil(w / 4) / vw)  # blocks of VW pixels per class
        wq, hp = blocks * vw + pad // 2 + 2, h + 2 * pad
        planes = be._empty((4, hp, wq))
        be._run(be.kernel("horizon_classes", "pad_planes", *defines), (4 * wq, hp), depth.data,
                i(w), i(h), i(pad), i(wq), i(hp), planes.data)
        tables = ("classes", params.radius, params.steps, camera.pixel_size, pad, wq, hp, *key)
        made: list[tuple[np.ndarray, ...]] = []  # the host tables, made once on a miss

        def part(k: int) -> Callable[[], np.ndarray]:
            def make() -> np.ndarray:
                if not made:
                    made.append(class_tables(params, camera, samples, pad, wq, hp))
                return made[0][k]
            return make

        cells = be._table((*tables, "cells"), part(0), np.int32)
        weights, steps, dirs = (be._table((*tables, n), part(k))
                                for k, n in enumerate(("weights", "steps", "dirs"), 1))
        be._run(choice.kernel, (4 * blocks, h), planes.data, i(wq), i(hp), i(pad),
                normals.data, None if mask is None else mask.data, cells.data, weights.data,
                steps.data, dirs.data, i(w), i(h), i(samples.count), i(params.steps),
                out.data, local=CPU_TAP_GROUP)
        return out
    padded = be._empty((h + 3, w + 3))
    be._run(be.kernel("horizon", "pad", *defines), (w + 3, h + 3), depth.data,
            be._i(w), be._i(h), padded.data)
    be._run(choice.kernel, ((w + vw - 1) // vw, h), depth.data, padded.data, normals.data,
            None if mask is None else mask.data, slices.data, rotation.data,
            step_offset.data, i(w), i(h), i(samples.count), i(params.steps),
            r(params.radius), r(camera.fx), r(camera.fy), r(camera.cx), r(camera.cy),
            r(camera.pixel_size), out.data, local=None if vw == 1 else CPU_TAP_GROUP)
    return out

"""The horizon AO estimator (SPEC stage 5, "horizon") on OpenCL: the launchers of
``kernels/horizon.cl`` and ``kernels/horizon_classes.cl`` (the kernel is chosen in
:meth:`SSAOLaunchers.ssao_choice`).

Two kernels:

- ``horizon_classes`` (the default with an orthographic camera, e.g. the texture view):
  VW pixels of one jitter class (x ≡ c mod 4, so every tap has the same offset from each of
  them) per work-item, read from the depth split into its four column classes with a margin
  of the taps' reach (``pad_planes``): each tap is four contiguous vector loads with scalar
  bilinear weights, and no square root. On the GPU shape (VW = 1) a work-group is one row of
  one class, so a warp's taps are runs of consecutive words.
- ``horizon`` (the plain kernel: perspective cameras, reaches too long to pad, and
  ``ssao_tile="global"``): VW horizontally adjacent pixels per work-item on the CPU shape
  (explicit vector types: PoCL does not vectorise a kernel with a tap loop itself), one on
  the GPU shape (global size rounded up to work-groups, with the bounds test of common.cl's
  IN_RANGE), over the depth's small padded copy (common.cl's ``pad``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyopencl.array as cla

from ...params import Camera, SSAOParams
from ...sampling import SampleSet
from ..ssao_setup import class_planes, class_tables

#: CPU shape: the work-group of the tap-loop kernels (the global SSAO kernel, both horizon
#: kernels), the same for every image so that PoCL compiles each kernel once (it specialises
#: a kernel for each work-group size it is launched with, about 0.4–0.7 s each, which made a
#: new image size cost more than the SSAO itself); global sizes are rounded up to it and the
#: kernels return for work-items past the image. (The straight-line kernels keep PoCL's own
#: choice: a fixed group made ``pad_planes`` about 3 ms slower at Full HD.)
CPU_TAP_GROUP = (64, 1)
#: GPU shape: the work-group of ``horizon_classes``, one row of one jitter class; the planes'
#: blocks are a multiple of it, so that no warp mixes classes (every tap of a warp is one run
#: of consecutive entries).
GPU_CLASS_GROUP = (128, 1)

if TYPE_CHECKING:
    from .ssao import SSAOChoice, SSAOLaunchers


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
        gpu = be._gpu
        geo = class_planes(camera, params, (h, w), vw, GPU_CLASS_GROUP[0] if gpu else 1)
        planes = be._empty((4, geo.hp, geo.wq))
        be._run(be.kernel("horizon_classes", "pad_planes", *defines), (4 * geo.wq, geo.hp),
                depth.data, i(w), i(h), i(geo.pad), i(geo.wq), i(geo.hp), planes.data)
        tables = ("classes", params.radius, params.steps, camera.pixel_size, geo, *key)
        made: list[tuple[np.ndarray, ...]] = []  # the host tables, made once on a miss

        def part(k: int) -> Callable[[], np.ndarray]:
            def make() -> np.ndarray:
                if not made:
                    made.append(class_tables(params, camera, samples, geo))
                return made[0][k]
            return make

        cells = be._table((*tables, "cells"), part(0), np.int32)
        weights, steps, dirs = (be._table((*tables, n), part(k))
                                for k, n in enumerate(("weights", "steps", "dirs"), 1))
        be._run(choice.kernel, (4 * geo.blocks, h), planes.data, i(geo.wq), i(geo.hp),
                i(geo.pad), i(geo.blocks), normals.data, None if mask is None else mask.data,
                cells.data, weights.data, steps.data, dirs.data, i(w), i(h),
                i(samples.count), i(params.steps), out.data,
                local=GPU_CLASS_GROUP if gpu else CPU_TAP_GROUP)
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

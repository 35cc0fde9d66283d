"""The horizon AO estimator (SPEC stage 5, "horizon") on OpenCL: the launcher of
``kernels/horizon.cl`` (the kernel is chosen in :meth:`SSAOLaunchers.ssao_choice`).

VW horizontally adjacent pixels per work-item on the CPU shape (the device's preferred
vector width, explicit vector types: PoCL does not vectorise a kernel with a tap loop
itself), one on the GPU shape (global size rounded up to work-groups, with the bounds test
of common.cl's IN_RANGE). The depth is first copied to its padded form (common.cl's
``pad``), so that every bilinear tap needs no addressing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pyopencl.array as cla

from ...params import Camera, SSAOParams
from ...sampling import SampleSet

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
    padded = be._empty((h + 3, w + 3))
    be._run(be.kernel("horizon", "pad", *defines), (w + 3, h + 3), depth.data,
            be._i(w), be._i(h), padded.data)
    out = be._empty((h, w))
    r, i = be._r, be._i
    be._run(choice.kernel, ((w + vw - 1) // vw, h), depth.data, padded.data, normals.data,
            None if mask is None else mask.data, slices.data, rotation.data,
            step_offset.data, i(w), i(h), i(samples.count), i(params.steps),
            r(params.radius), r(camera.fx), r(camera.fy), r(camera.cx), r(camera.cy),
            r(camera.pixel_size), out.data)
    return out

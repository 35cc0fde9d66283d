"""The horizon AO estimator (SPEC stage 5, "horizon") on OpenCL: the launcher of
``opencl/horizon.cl``.

VW horizontally adjacent pixels per work-item on the CPU shape (the device's preferred
vector width, explicit vector types: PoCL does not vectorise a kernel with a tap loop
itself), one on the GPU shape (global size rounded up to work-groups, with the bounds test
of common.cl's IN_RANGE). The depth is first copied to its
padded form (common.cl's ``pad``), so that every bilinear tap needs no addressing.
"""

from __future__ import annotations

from typing import Any

from ..params import Camera, SSAOParams
from ..sampling import SampleSet


def ssao_horizon(backend: Any, depth: Any, normals: Any, mask: Any | None, camera: Camera,
                 params: SSAOParams, samples: SampleSet, edge: str) -> Any:
    """Raw horizon A (H, W) on ``backend`` (an OpenCLBackend); masked pixels get 1."""
    assert samples.step_offset is not None, "not a horizon sample set"
    h, w = depth.shape
    vw = 1 if backend._gpu else backend.vector_width
    defines = [f"VW={vw}"]
    if camera.is_perspective:
        defines.append("PERSPECTIVE")
    if mask is not None:
        defines.append("HAS_MASK")
    if edge == "wrap":
        defines.append("EDGE_WRAP")
    key = ("horizon", samples.offsets.tobytes(), samples.rotation.tobytes(),
           samples.step_offset.tobytes())
    slices = backend._table(("slices", *key), samples.offsets[:, :2])
    rotation = backend._table(("rotation", *key), samples.rotation)
    step_offset = backend._table(("step_offset", *key), samples.step_offset)
    padded = backend._empty((h + 3, w + 3))
    backend._run(backend.kernel("horizon", "pad", *defines), (w + 3, h + 3), depth.data,
                 backend._i(w), backend._i(h), padded.data)
    out = backend._empty((h, w))
    r, i = backend._r, backend._i
    backend._run(backend.kernel("horizon", "horizon", *defines), ((w + vw - 1) // vw, h),
                 depth.data,
                 padded.data, normals.data, None if mask is None else mask.data, slices.data,
                 rotation.data, step_offset.data, i(w), i(h), i(samples.count),
                 i(params.steps), r(params.radius), r(camera.fx), r(camera.fy),
                 r(camera.cx), r(camera.cy), r(camera.pixel_size), out.data)
    return out

"""OpenCL launchers of the fur direction estimate and the strand composite (``strand.cl``).

The math is :mod:`furao.direction`'s and NumPy's ``strand_composite``; the Gaussian smoothing
of the estimate is the backend's own blur.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pyopencl.array as cla

from ...direction import FLAT_TRACE
from ...params import Camera, PhongComposite

if TYPE_CHECKING:
    from .backend import OpenCLBackend


def structure_products(be: OpenCLBackend, plane: cla.Array,
                       edge: str) -> tuple[cla.Array, cla.Array, cla.Array]:
    plane = be._real_array(plane)
    h, w = plane.shape
    outs = (be._empty((h, w)), be._empty((h, w)), be._empty((h, w)))
    knl = be.kernel("strand", "structure_products", *(["EDGE_WRAP"] if edge == "wrap" else []))
    be._run(knl, (w, h), plane.data, be._i(w), be._i(h), *(o.data for o in outs))
    return outs


def orientation(be: OpenCLBackend, jxx: cla.Array, jxy: cla.Array,
                jyy: cla.Array) -> cla.Array:
    jxx, jxy, jyy = (be._real_array(a) for a in (jxx, jxy, jyy))
    h, w = jxx.shape
    out = be._empty((h, w, 2))
    be._run(be.kernel("strand", "orientation"), (h * w,), jxx.data, jxy.data, jyy.data,
            be._i(h * w), be._r(FLAT_TRACE), out.data)
    return out


def strand_composite(be: OpenCLBackend, albedo: cla.Array, ao: cla.Array | None,
                     normals: cla.Array, depth: cla.Array, mask: cla.Array | None,
                     camera: Camera, phong: PhongComposite, direction: cla.Array) -> cla.Array:
    albedo, normals, depth, direction = (be._real_array(a)
                                         for a in (albedo, normals, depth, direction))
    h, w = depth.shape
    defines, ao, prm = be.composite_setup(ao, mask, camera, phong, specular=False, eye=True)
    out = be._empty((h, w, 3))
    be._run(be.kernel("strand", "strand_composite", *defines), (w, h), albedo.data,
            None if ao is None else ao.data, normals.data, depth.data,
            None if mask is None else mask.data, direction.data, prm.data, be._i(w),
            be._i(h), out.data)
    return out

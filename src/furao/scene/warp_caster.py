# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""The Warp ray-casting kernel of :mod:`furao.scene.gbuffer` (one thread per pixel).

Imported on first use of the Warp caster (it needs warp-lang). The formulas are the NumPy
caster's, in float32; ``Frame.mode`` selects the uv: 0 vertex, 1 spherical, 2 box.
"""

import warp as wp


@wp.struct
class Frame:
    """One frame in the mesh's object space, plus the mesh's UV projection constants."""

    eye: wp.vec3
    rot: wp.mat33
    fx: float
    fy: float
    cx: float
    cy: float
    far: float
    mode: int
    center: wp.vec3
    lo: wp.vec3
    inv_extent: float
    x0: int
    """Pixel rectangle [x0, x1) × [y0, y1) outside which no ray meets the mesh."""
    y0: int
    x1: int
    y1: int


@wp.func
def background(far: float, x: int, y: int, depth: wp.array2d(dtype=float),
               normals: wp.array3d(dtype=float), uv: wp.array3d(dtype=float),
               mask: wp.array2d(dtype=wp.uint8)):
    """A pixel that sees no surface: depth ``far``, normal −z, uv 0, masked."""
    depth[y, x] = far
    normals[y, x, 0] = 0.0
    normals[y, x, 1] = 0.0
    normals[y, x, 2] = -1.0
    uv[y, x, 0] = 0.0
    uv[y, x, 1] = 0.0
    mask[y, x] = wp.uint8(1)


@wp.kernel(module="unique", module_options={"enable_backward": False})
def gbuffer_kernel(mesh: wp.uint64, indices: wp.array(dtype=wp.int32),
                   points: wp.array(dtype=wp.vec3), vnormals: wp.array(dtype=wp.vec3),
                   vuv: wp.array(dtype=wp.vec2), fr: Frame, depth: wp.array2d(dtype=float),
                   normals: wp.array3d(dtype=float), uv: wp.array3d(dtype=float),
                   mask: wp.array2d(dtype=wp.uint8)):
    y, x = wp.tid()
    dv = wp.vec3((float(x) + 0.5 - fr.cx) / fr.fx, (float(y) + 0.5 - fr.cy) / fr.fy, 1.0)
    dlen = wp.length(dv)
    d = wp.transpose(fr.rot) @ (dv / dlen)
    if x < fr.x0 or x >= fr.x1 or y < fr.y0 or y >= fr.y1:
        background(fr.far, x, y, depth, normals, uv, mask)
        return
    q = wp.mesh_query_ray(mesh, fr.eye, d, fr.far * dlen)
    if not q.result:
        background(fr.far, x, y, depth, normals, uv, mask)
        return
    i0 = indices[q.face * 3]
    i1 = indices[q.face * 3 + 1]
    i2 = indices[q.face * 3 + 2]
    w0 = q.u
    w1 = q.v
    w2 = 1.0 - q.u - q.v
    p0 = points[i0]
    ng = wp.normalize(wp.cross(points[i1] - p0, points[i2] - p0))
    n = wp.normalize(vnormals[i0] * w0 + vnormals[i1] * w1 + vnormals[i2] * w2)
    if wp.dot(ng, d) > 0.0:
        ng = -ng
        n = -n
    if wp.dot(n, d) >= 0.0:
        n = ng
    nv = fr.rot @ n
    depth[y, x] = q.t / dlen
    normals[y, x, 0] = nv[0]
    normals[y, x, 1] = nv[1]
    normals[y, x, 2] = nv[2]
    tu = float(0.0)
    tv = float(0.0)
    if fr.mode == 0:
        t = vuv[i0] * w0 + vuv[i1] * w1 + vuv[i2] * w2
        tu = t[0]
        tv = t[1]
    else:
        hit = fr.eye + d * q.t
        if fr.mode == 1:
            c = hit - fr.center
            a = wp.atan2(c[0], c[2]) / wp.pi
            tu = a - 2.0 * wp.floor(a / 2.0)
            r = wp.max(wp.length(c), 1.0e-30)
            tv = 0.5 + wp.asin(wp.clamp(c[1] / r, -1.0, 1.0)) / wp.pi
        else:
            b = (hit - fr.lo) * fr.inv_extent
            ax = wp.abs(ng[0])
            ay = wp.abs(ng[1])
            az = wp.abs(ng[2])
            if ax >= ay and ax >= az:
                tu = b[2]
                tv = b[1]
            elif ay >= az:
                tu = b[0]
                tv = b[2]
            else:
                tu = b[0]
                tv = b[1]
    uv[y, x, 0] = tu
    uv[y, x, 1] = tv
    mask[y, x] = wp.uint8(0)

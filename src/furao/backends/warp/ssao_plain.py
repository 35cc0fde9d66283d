# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp SSAO kernels read from global memory or plain shared-memory tiles: the plain kernel
(any camera, any radius: the reference peer) and the first tiled kernel (any sample count).
Both estimators (hemisphere, SAO) share each kernel body, the estimator a compile-time switch."""

from typing import Any

import warp as wp

from .common import OPTIONS, bilinear_of, smoothstep01, variant
from .ssao_common import TILE_H, TILE_W, Cam, frame_tangent, sao_finish, sao_term


def ssao_plain_kernel(method: str, perspective: bool, masked: bool, wrap: bool) -> Any:
    """SSAO, one thread per pixel, bilinear depth reads from global memory (any camera)."""

    def build() -> Any:
        bilinear = bilinear_of(wrap)
        hemisphere = method == "hemisphere"

        @wp.func
        def position(u: float, v: float, z: float, cam: Cam) -> wp.vec3:
            if wp.static(perspective):
                return wp.vec3((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z)
            return wp.vec3(u * cam.pixel, v * cam.pixel, z)

        @wp.kernel(module="unique", module_options=OPTIONS)
        def ssao(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            rot = rotation[(y % 4) * 4 + x % 4]
            cxp = float(x) + 0.5
            cyp = float(y) + 0.5
            p = position(cxp, cyp, depth[y, x], cam)
            count = offsets.shape[0]
            total = float(0.0)
            if wp.static(hemisphere):
                t = frame_tangent(n, rot[0], rot[1])
                b = wp.cross(n, t)
                for i in range(count):
                    k = offsets[i]
                    s = p + (t * k[0] + b * k[1] + n * k[2]) * cam.radius
                    sz = s[2]
                    if wp.static(perspective):
                        safe = wp.max(sz, cam.near)
                        u = cam.fx * s[0] / safe + cam.cx
                        v = cam.fy * s[1] / safe + cam.cy
                    else:
                        u = s[0] / cam.pixel
                        v = s[1] / cam.pixel
                    zs = bilinear(depth, u, v)
                    occluded = zs <= sz - cam.bias
                    if wp.static(perspective):
                        occluded = occluded and sz > cam.near
                    if occluded:
                        dz = wp.abs(p[2] - zs)
                        weight = float(1.0)
                        if dz > cam.radius:
                            weight = smoothstep01(cam.radius / dz)
                        total += weight
                a = 1.0 - total / float(count)
            else:
                if wp.static(perspective):
                    screen_r = cam.radius * cam.fx / p[2]
                else:
                    screen_r = cam.radius / cam.pixel
                for i in range(count):
                    k = offsets[i]
                    dx = (k[0] * rot[0] - k[1] * rot[1]) * screen_r
                    dy = (k[1] * rot[0] + k[0] * rot[1]) * screen_r
                    u = cxp + dx
                    v = cyp + dy
                    d = (position(u, v, bilinear(depth, u, v), cam) - p) * cam.inv_r
                    total += sao_term(wp.dot(d, d), wp.dot(d, n), cam.bias_r)
                a = sao_finish(total, cam)
            out[y, x] = a

        return ssao

    return variant(("ssao_plain", method, perspective, masked, wrap), build)


def ssao_tiled_kernel(method: str, masked: bool, apron: int) -> Any:
    """Orthographic SSAO over shared-memory tiles (launch with ``wp.launch_tiled``).

    Each block loads its TILE_H × TILE_W pixels' depth plus an ``apron`` from an already
    padded depth (so the edge addressing is done once, by :func:`pad_kernel`), then every
    sample reads its four bilinear texels from shared memory. Valid while the screen radius
    R/pixel + 1 stays inside the apron; the launcher picks the apron.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron

        @wp.func
        def sample(tile: wp.tile(dtype=float, shape=(th, tw)), u: float, v: float) -> float:
            """Bilinear depth at tile coordinates (u, v) (texel centres at integers)."""
            x0 = wp.floor(u)
            y0 = wp.floor(v)
            wx = u - x0
            wy = v - y0
            xi = int(x0)
            yi = int(y0)
            z00 = wp.tile_extract(tile, yi, xi)
            z01 = wp.tile_extract(tile, yi, xi + 1)
            z10 = wp.tile_extract(tile, yi + 1, xi)
            z11 = wp.tile_extract(tile, yi + 1, xi + 1)
            top = z00 + (z01 - z00) * wx
            return top + (z10 + (z11 - z10) * wx - top) * wy

        @wp.kernel(module="unique", module_options=OPTIONS)
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                storage="shared", bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            inv_px = 1.0 / cam.pixel
            for pix in range(lane, TILE_H * TILE_W, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = by * TILE_H + ly
                x = bx * TILE_W + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = wp.tile_extract(tile, ly + apron, lx + apron)
                # tile coordinates of this pixel's centre, minus the bilinear half-texel
                bu = float(lx + apron)
                bv = float(ly + apron)
                total = float(0.0)
                if wp.static(hemisphere):
                    t = frame_tangent(n, rot[0], rot[1])
                    b = wp.cross(n, t)
                    su = wp.vec3(t[0], b[0], n[0]) * (cam.radius * inv_px)
                    sv = wp.vec3(t[1], b[1], n[1]) * (cam.radius * inv_px)
                    sw = wp.vec3(t[2], b[2], n[2]) * cam.radius
                    zb = pz - cam.bias
                    for i in range(count):
                        k = offsets[i]
                        kk = wp.vec3(k[0], k[1], k[2])
                        u = bu + wp.dot(su, kk)
                        v = bv + wp.dot(sv, kk)
                        limit = zb + wp.dot(sw, kk)
                        zs = sample(tile, u, v)
                        if zs <= limit:
                            dz = wp.abs(pz - zs)
                            weight = float(1.0)
                            if dz > cam.radius:
                                weight = smoothstep01(cam.radius / dz)
                            total += weight
                    a = 1.0 - total / float(count)
                else:
                    rs = cam.radius * inv_px
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    sv = cam.pixel * cam.inv_r
                    for i in range(count):
                        k = offsets[i]
                        dx = k[0] * rc - k[1] * rn
                        dy = k[1] * rc + k[0] * rn
                        u = bu + dx
                        v = bv + dy
                        zq = sample(tile, u, v)
                        vx = dx * sv
                        vy = dy * sv
                        vz = (zq - pz) * cam.inv_r
                        vv = vx * vx + vy * vy + vz * vz
                        vn = vx * n[0] + vy * n[1] + vz * n[2]
                        total += sao_term(vv, vn, cam.bias_r)
                    a = sao_finish(total, cam)
                out[y, x] = a

        return ssao

    return variant(("ssao_tiled", method, masked, apron), build)


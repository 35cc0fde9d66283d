# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp SSAO kernels over tiles of bilinear terms, tuned for throughput: the fast tiled kernel,
the quad kernel (the default orthographic one) and the quad kernel of perspective cameras.
Both estimators (hemisphere, SAO) share each kernel body, the estimator a compile-time switch."""

from typing import Any

import warp as wp

from .common import OPTIONS, clamp_index, smoothstep01, variant
from .ssao_common import (
    QUAD_BLOCKS,
    SAMPLE_TILE,
    TILE_H,
    TILE_THREADS,
    TILE_W,
    Cam,
    HemiPixel,
    floor_small,
    frame_tangent,
    hemi_pixel,
    hemi_tap_point,
    quad_blend,
    quad_layout,
    quad_terms,
    sao_finish,
    sao_tap_term,
    sao_term,
)


def ssao_fast_kernel(method: str, masked: bool, apron: int, fast_math: bool) -> Any:
    """Orthographic SSAO over shared-memory tiles, tuned for throughput.

    Same contract as :func:`ssao_tiled_kernel`, and also: the sample table sits in shared
    memory; the texel pair is found with float rounding (:func:`floor_small`) and one
    float→int conversion per sample instead of four; the tile rows are padded to an odd
    stride (fewer bank conflicts); per-pixel constants are folded so that each sample
    costs three FMAs per coordinate; ``fast_math`` (CUDA only) makes the divisions
    approximate.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron + 1
        ftw = float(tw)
        tsize = th * tw

        @wp.func
        def sample(tile: wp.tile(dtype=float, shape=(tsize,)), um: float, vm: float) -> float:
            """Bilinear depth at tile coordinates (um, vm) less half a texel."""
            x0 = floor_small(um)
            y0 = floor_small(vm)
            wx = (um - x0) + 0.5
            wy = (vm - y0) + 0.5
            j = int(y0 * ftw + x0)
            z00 = wp.tile_extract(tile, j)
            z01 = wp.tile_extract(tile, j + 1)
            z10 = wp.tile_extract(tile, j + tw)
            z11 = wp.tile_extract(tile, j + tw + 1)
            top = z00 + (z01 - z00) * wx
            return top + ((z10 + (z11 - z10) * wx) - top) * wy

        @wp.kernel(module="unique", module_options={**OPTIONS, "fast_math": fast_math})
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile2 = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                 storage="shared", bounds_check=False)
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                 storage="shared", bounds_check=True)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            inv_px = 1.0 / cam.pixel
            radius = cam.radius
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
                pz = wp.tile_extract(tile, (ly + apron) * tw + lx + apron)
                # SPEC's x' = u − 0.5 in tile coordinates, minus another 0.5 for floor_small
                bu = float(lx + apron) - 0.5
                bv = float(ly + apron) - 0.5
                total = float(0.0)
                if wp.static(hemisphere):
                    t = frame_tangent(n, rot[0], rot[1])
                    b = wp.cross(n, t)
                    s = radius * inv_px
                    su0 = t[0] * s
                    su1 = b[0] * s
                    su2 = n[0] * s
                    sv0 = t[1] * s
                    sv1 = b[1] * s
                    sv2 = n[1] * s
                    sw0 = t[2] * radius
                    sw1 = b[2] * radius
                    sw2 = n[2] * radius
                    zb = pz - cam.bias
                    for i in range(count):
                        k = wp.tile_extract(table, i)
                        um = ((bu + su0 * k[0]) + su1 * k[1]) + su2 * k[2]
                        vm = ((bv + sv0 * k[0]) + sv1 * k[1]) + sv2 * k[2]
                        limit = ((zb + sw0 * k[0]) + sw1 * k[1]) + sw2 * k[2]
                        zs = sample(tile, um, vm)
                        if zs <= limit:
                            dz = wp.abs(pz - zs)
                            weight = float(1.0)
                            if dz > radius:
                                weight = smoothstep01(radius / dz)
                            total += weight
                    a = 1.0 - total / float(count)
                else:
                    rs = radius * inv_px
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    # with v/R: v·n's screen part is k0·A + k1·B; |v_xy|² is α²·(R_s·px/R)²
                    sv = cam.pixel * cam.inv_r
                    coef_a = sv * (rc * n[0] + rn * n[1])
                    coef_b = sv * (rc * n[1] - rn * n[0])
                    rpx2 = (rs * sv) * (rs * sv)
                    nz = n[2]
                    inv_r = cam.inv_r
                    bias_r = cam.bias_r
                    for i in range(count):
                        k = wp.tile_extract(table, i)
                        um = (bu + k[0] * rc) - k[1] * rn
                        vm = (bv + k[1] * rc) + k[0] * rn
                        vz = (sample(tile, um, vm) - pz) * inv_r
                        vv = vz * vz + k[3] * rpx2
                        vn = (vz * nz + k[0] * coef_a) + k[1] * coef_b
                        total += sao_term(vv, vn, bias_r)
                    a = sao_finish(total, cam)
                out[y, x] = a

        return ssao

    return variant(("ssao_fast", method, masked, apron, fast_math), build)


def ssao_quad_kernel(method: str, masked: bool, apron: int, fast_math: bool) -> Any:
    """Orthographic SSAO over a tile of bilinear terms (launch with ``wp.launch_tiled``).

    Same contract, padded depth and block shape as :func:`ssao_fast_kernel`. The block
    first turns its depth tile into one (P, Dx, Dy, Dxy) entry per texel quad
    (:func:`quad_terms`), so that a sample reads one 16-byte word instead of four texels and
    blends with three FMAs: zs = (P + Dy·wy) + wx·(Dx + Dxy·wy), with wx, wy ∈ [−½, ½] the
    offsets from the quad's centre, which float rounding (:func:`floor_small`) gives in one
    add each. Hemisphere: when the block's depth range is within R no sample can be
    down-weighted, and the block runs a loop without the range weight. The block size must
    divide TILE_THREADS.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        rows, stride, size = quad_layout(apron)
        fstride = float(stride)
        live = rows * stride

        @wp.func
        def hemi_sample(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k: wp.vec4,
                        hp: HemiPixel, radius: float, weighted: bool) -> float:
            tap = hemi_tap_point(hp, k[0], k[1], k[2])
            um = tap[0]
            vm = tap[1]
            limit = tap[2]
            x0 = floor_small(um)
            y0 = floor_small(vm)
            q = wp.tile_extract(quad, int(y0 * fstride + x0))
            zs = quad_blend(q, um - x0, vm - y0)
            weight = float(1.0)
            if weighted:
                # 1 within R, R/|Δz| beyond, so one smoothstep covers both cases (and
                # R = 0 in float32, a radius below its range, gives 1 where Δz = 0, not 0/0)
                dz = wp.abs(hp.pz - zs)
                t = wp.where(dz <= radius, 1.0, radius / dz)
                weight = t * t * (3.0 - 2.0 * t)
            return wp.where(zs <= limit, weight, 0.0)

        @wp.func
        def sao_sample(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k: wp.vec4, bu: float,
                       bv: float, rc: float, rn: float, pzr: float, inv_r: float,
                       coef_a: float, coef_b: float, nz: float, bias_r: float) -> float:
            um = (bu + k[0] * rc) - k[1] * rn
            vm = (bv + k[1] * rc) + k[0] * rn
            x0 = floor_small(um)
            y0 = floor_small(vm)
            wx = um - x0
            wy = vm - y0
            q = wp.tile_extract(quad, int(y0 * fstride + x0))
            return sao_tap_term(quad_blend(q, wx, wy), k[0], k[1], k[3], pzr, inv_r, coef_a,
                                coef_b, nz, bias_r)

        @wp.kernel(module="unique", module_options={**OPTIONS, "fast_math": fast_math},
                   launch_bounds=(TILE_THREADS, QUAD_BLOCKS))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            oy = by * TILE_H
            ox = bx * TILE_W
            quad = wp.tile_zeros(shape=(size,), dtype=wp.vec4, storage="shared")
            threads = wp.block_dim()
            lo = float(3.0e38)
            hi = float(-3.0e38)
            fills = size // threads
            for f in range(fills):
                e = f * threads + lane
                terms = wp.vec4(0.0)
                if e < live:
                    r = e // stride
                    c = e - r * stride
                    z00 = padded[oy + r, ox + c]
                    z01 = padded[oy + r, ox + c + 1]
                    z10 = padded[oy + r + 1, ox + c]
                    z11 = padded[oy + r + 1, ox + c + 1]
                    terms = quad_terms(z00, z01, z10, z11)
                    lo = wp.min(lo, wp.min(wp.min(z00, z01), wp.min(z10, z11)))
                    hi = wp.max(hi, wp.max(wp.max(z00, z01), wp.max(z10, z11)))
                quad[e] = terms  # every thread assigns (the assignment synchronises)
            table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                 storage="shared", bounds_check=True)
            weighted = True
            if wp.static(hemisphere):
                low = wp.tile_extract(wp.tile_min(wp.tile(lo)), 0)
                high = wp.tile_extract(wp.tile_max(wp.tile(hi)), 0)
                weighted = not (high - low <= cam.radius)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            radius = cam.radius
            inv_r = cam.inv_r
            bias_r = cam.bias_r
            for pix in range(lane, TILE_H * TILE_W, threads):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = oy + ly
                x = ox + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = padded[y + apron, x + apron]
                total = float(0.0)
                if wp.static(hemisphere):
                    # tile coordinates of SPEC's x' = u − 0.5, less ½ more for floor_small
                    hp = hemi_pixel(n, rot, pz, lx, ly, apron, cam)
                    hp.bu = hp.bu - 0.5
                    hp.bv = hp.bv - 0.5
                    if weighted:
                        for i in range(count):
                            total += hemi_sample(quad, wp.tile_extract(table, i), hp, radius,
                                                 True)
                    else:
                        for i in range(count):
                            total += hemi_sample(quad, wp.tile_extract(table, i), hp, radius,
                                                 False)
                    out[y, x] = 1.0 - total / float(count)
                else:
                    rs = radius / cam.pixel
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    sv = cam.pixel * inv_r
                    coef_a = sv * (rc * n[0] + rn * n[1])
                    coef_b = sv * (rc * n[1] - rn * n[0])
                    bu = float(lx + apron) - 0.5
                    bv = float(ly + apron) - 0.5
                    pzr = pz * inv_r
                    for i in range(count):
                        total += sao_sample(quad, wp.tile_extract(table, i), bu, bv, rc, rn,
                                            pzr, inv_r, coef_a, coef_b, n[2], bias_r)
                    out[y, x] = sao_finish(total, cam)

        return ssao

    return variant(("ssao_quad", method, masked, apron, fast_math), build)


def quad_plane_kernel() -> Any:
    """The (H + 1) × (W + 1) texel quads of a plane under clamp addressing: entry (r, c)
    holds texels (r − 1, c − 1), (r − 1, c), (r, c − 1), (r, c), clamped, so that every
    quad a clamped bilinear lookup can touch is one entry (launch over (H + 1, W + 1))."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
        def quads(plane: wp.array2d(dtype=float), out: wp.array2d(dtype=wp.vec4)):
            r, c = wp.tid()
            h = plane.shape[0]
            w = plane.shape[1]
            y0 = clamp_index(r - 1, h)
            y1 = clamp_index(r, h)
            x0 = clamp_index(c - 1, w)
            x1 = clamp_index(c, w)
            out[r, c] = wp.vec4(plane[y0, x0], plane[y0, x1], plane[y1, x0], plane[y1, x1])

        return quads

    return variant(("quad_plane",), build)


#: Largest (H + 1)·(W + 1) of :func:`ssao_quad_perspective_kernel`: its quad index is float
#: arithmetic, exact below 2^24.
QUAD_PERSPECTIVE_LIMIT = 1 << 24


def ssao_quad_perspective_kernel(method: str, masked: bool, fast_math: bool) -> Any:
    """Perspective SSAO, one thread a pixel, each tap one read of a clamped texel quad
    (:func:`quad_plane_kernel`), so a tap needs no edge addressing: the tap position is
    clamped to the quads, where a clamped quad's texels do not depend on the weights. The
    results of :func:`ssao_plain_kernel` with clamp edges, to float32 rounding.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"

        @wp.func
        def lookup(quads: wp.array(dtype=wp.vec4), um: float, vm: float, wm: float,
                   hm: float, row: float) -> float:
            """Clamped bilinear depth at tap coordinates (um, vm) = SPEC's (x', y') − ½.

            The lower bound sits just inside −1.5, which would round (ties to even) to −2.
            """
            uc = wp.clamp(um, -1.49, wm)
            vc = wp.clamp(vm, -1.49, hm)
            x0 = floor_small(uc)
            y0 = floor_small(vc)
            wx = (uc - x0) + 0.5
            wy = (vc - y0) + 0.5
            q = quads[int(y0 * row + (x0 + (row + 1.0)))]
            # SPEC's convex blend (as the plain kernel): exact at the texels, and its error
            # scales with the result even where neighbouring depths differ by far
            top = q[0] * (1.0 - wx) + q[1] * wx
            bottom = q[2] * (1.0 - wx) + q[3] * wx
            return top * (1.0 - wy) + bottom * wy

        @wp.kernel(module="unique", module_options={**OPTIONS, "fast_math": fast_math})
        def ssao(depth: wp.array2d(dtype=float), quads: wp.array(dtype=wp.vec4),
                 normals: wp.array3d(dtype=float), mask: wp.array2d(dtype=wp.uint8),
                 offsets: wp.array(dtype=wp.vec4), rotation: wp.array(dtype=wp.vec2),
                 cam: Cam, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            h = depth.shape[0]
            w = depth.shape[1]
            row = float(w + 1)
            wm = float(w) - 1.5
            hm = float(h) - 1.5
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            rot = rotation[(y % 4) * 4 + x % 4]
            pz = depth[y, x]
            ax = (float(x) + 0.5 - cam.cx) / cam.fx
            ay = (float(y) + 0.5 - cam.cy) / cam.fy
            count = offsets.shape[0]
            total = float(0.0)
            radius = cam.radius
            if wp.static(hemisphere):
                t = frame_tangent(n, rot[0], rot[1])
                b = wp.cross(n, t)
                # S scaled by (fx, fy, 1): the projection is then x' − ½ = S'x/Sz + cx − 1
                ex = wp.vec3(t[0] * cam.fx, b[0] * cam.fx, n[0] * cam.fx) * radius
                ey = wp.vec3(t[1] * cam.fy, b[1] * cam.fy, n[1] * cam.fy) * radius
                ez = wp.vec3(t[2], b[2], n[2]) * radius
                sx0 = ax * pz * cam.fx
                sy0 = ay * pz * cam.fy
                cxm = cam.cx - 1.0
                cym = cam.cy - 1.0
                near = cam.near
                for i in range(count):
                    k = offsets[i]
                    sx = ((sx0 + ex[0] * k[0]) + ex[1] * k[1]) + ex[2] * k[2]
                    sy = ((sy0 + ey[0] * k[0]) + ey[1] * k[1]) + ey[2] * k[2]
                    sz = ((pz + ez[0] * k[0]) + ez[1] * k[1]) + ez[2] * k[2]
                    inv = 1.0 / wp.max(sz, near)
                    zs = lookup(quads, sx * inv + cxm, sy * inv + cym, wm, hm, row)
                    # 1 within R, R/|Δz| beyond (no 0/0 where R is 0 in float32)
                    dz = wp.abs(pz - zs)
                    tw = wp.where(dz <= radius, 1.0, wp.min(radius / dz, 1.0))
                    weight = tw * tw * (3.0 - 2.0 * tw)
                    total += wp.where(zs <= sz - cam.bias and sz > near, weight, 0.0)
                out[y, x] = 1.0 - total / float(count)
            else:
                screen_r = radius * cam.fx / pz
                rc = rot[0] * screen_r
                rn = rot[1] * screen_r
                um0 = float(x) - 0.5
                vm0 = float(y) - 0.5
                inv_r = cam.inv_r
                ifx = 1.0 / cam.fx
                ify = 1.0 / cam.fy
                px = ax * pz * inv_r
                py = ay * pz * inv_r
                pzr = pz * inv_r
                for i in range(count):
                    k = offsets[i]
                    dx = k[0] * rc - k[1] * rn
                    dy = k[1] * rc + k[0] * rn
                    zr = lookup(quads, um0 + dx, vm0 + dy, wm, hm, row) * inv_r
                    # Q − P over R, with Q at the unclamped tap (as the reference)
                    vx = (ax + dx * ifx) * zr - px
                    vy = (ay + dy * ify) * zr - py
                    vz = zr - pzr
                    total += sao_term(vx * vx + vy * vy + vz * vz,
                                      vx * n[0] + vy * n[1] + vz * n[2], cam.bias_r)
                out[y, x] = sao_finish(total, cam)

        return ssao

    return variant(("ssao_quad_perspective", method, masked, fast_math), build)

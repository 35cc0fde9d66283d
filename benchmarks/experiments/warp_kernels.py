# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp kernel variants kept for benchmark studies (not in the product): word-reading and
16-pixel L* kernels, the two-pixel hemisphere kernel, the quadclass SSAO kernel."""

from typing import Any

import numpy as np
import warp as wp

from furao.backends.warp.common import OPTIONS, Y_ROW, lab_of_rgb, lstar_of_y, smoothstep01, variant
from furao.backends.warp.ssao_common import (
    MAGIC,
    QUAD_BLOCKS,
    SAMPLE_TILE,
    TILE_H,
    TILE_THREADS,
    TILE_W,
    Cam,
    HemiPixel,
    clamped_normal,
    hemi_pixel,
    hemi_tap_point,
    open_if_masked,
    quad_blend,
    quad_terms,
    sao_finish,
    sao_tap_term,
)


@wp.func
def pixel_codes(words: wp.array(dtype=wp.uint32), p: int, channels: int) -> wp.vec3i:
    """The R, G, B byte codes of pixel p of a uint8 image seen as 32-bit words, read from the
    one or two words that hold its ``channels`` bytes (grey: the one code three times)."""
    first = p * channels
    low = wp.uint64(words[first >> 2])
    pair = low | (wp.uint64(words[(first + channels - 1) >> 2]) << wp.uint64(32))
    shift = wp.uint64(8 * (first & 3))
    c0 = int((pair >> shift) & wp.uint64(255))
    if channels < 3:
        return wp.vec3i(c0, c0, c0)
    return wp.vec3i(c0, int((pair >> (shift + wp.uint64(8))) & wp.uint64(255)),
                    int((pair >> (shift + wp.uint64(16))) & wp.uint64(255)))


def lstar_u8_words_kernel(channels: int) -> Any:
    """L* of a uint8 image, 1 pixel per thread from the words that hold its bytes
    (:func:`pixel_codes`): a warp's loads and its stores are each one contiguous run (the
    4-pixel kernel's loads and stores stride 4·``channels`` and 16 bytes across a warp)."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
        def lstar1w(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                    out: wp.array(dtype=float)):
            p = wp.tid()
            c = pixel_codes(words, p, channels)
            if wp.static(channels < 3):
                yv = lut[c[0]]
            else:
                yv = Y_ROW[0] * lut[c[0]] + Y_ROW[1] * lut[c[1]] + Y_ROW[2] * lut[c[2]]
            out[p] = lstar_of_y(yv)

        return lstar1w

    return variant(("lstar_u8_words", channels), build)


def lab_u8_words_kernel(channels: int) -> Any:
    """L* and a*b* of a uint8 image, 1 pixel per thread from the words that hold its bytes
    (:func:`pixel_codes`); L* one float and a*b* one pair a thread."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
        def lab1w(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                  lstar: wp.array(dtype=float), ab: wp.array(dtype=wp.vec2)):
            p = wp.tid()
            c = pixel_codes(words, p, channels)
            lab_v = lab_of_rgb(wp.vec3(lut[c[0]], lut[c[1]], lut[c[2]]))
            lstar[p] = lab_v[0]
            ab[p] = wp.vec2(lab_v[1], lab_v[2])

        return lab1w

    return variant(("lab_u8_words", channels), build)




def lstar_u8x16_kernel(channels: int) -> Any:
    """L* of a uint8 image, 16 pixels per thread (4·``channels`` words in, 16 floats out)."""

    def build() -> Any:
        nw = 4 * channels  # 32-bit words per thread

        @wp.kernel(module="unique", module_options=OPTIONS)
        def lstar16(words: wp.array(dtype=wp.vec4ui), lut: wp.array(dtype=float),
                    out: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            w = wp.vector(length=nw, dtype=wp.uint32)
            for j in range(channels):
                v = words[t * channels + j]
                w[4 * j] = v[0]
                w[4 * j + 1] = v[1]
                w[4 * j + 2] = v[2]
                w[4 * j + 3] = v[3]
            for q in range(4):
                ls = wp.vec4()
                for p in range(4):
                    k = (4 * q + p) * channels
                    b0 = int((w[k // 4] >> wp.uint32(8 * (k % 4))) & wp.uint32(255))
                    if wp.static(channels < 3):
                        yv = lut[b0]
                    else:
                        b1 = int((w[(k + 1) // 4] >> wp.uint32(8 * ((k + 1) % 4)))
                                 & wp.uint32(255))
                        b2 = int((w[(k + 2) // 4] >> wp.uint32(8 * ((k + 2) % 4)))
                                 & wp.uint32(255))
                        yv = Y_ROW[0] * lut[b0] + Y_ROW[1] * lut[b1] + Y_ROW[2] * lut[b2]
                    ls[p] = lstar_of_y(yv)
                out[4 * t + q] = ls

        return lstar16

    return variant(("lstar_u8x16", channels), build)



def ssao_fast2_kernel(masked: bool, apron: int, fast_math: bool) -> Any:
    """The fast tiled hemisphere SSAO with two pixels a thread (launch with ``wp.launch_tiled``).

    Same tiles, padding and results as :func:`ssao_fast_kernel`; each thread evaluates the
    pixels (x, y) and (x, y + TILE_H/2) in one sample loop unrolled by 2, so each sample-table
    read and the loop overhead serve four samples, and the two pixels' dependent chains
    (shared load → bilinear → compare) overlap.
    """

    def build() -> Any:
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron + 1
        ftw = float(tw)
        tsize = th * tw
        pair = TILE_H * TILE_W // 2

        @wp.func
        def sample(tile: wp.tile(dtype=float, shape=(tsize,)), k: wp.vec4, hp: HemiPixel,
                   radius: float) -> float:
            kk = wp.vec3(k[0], k[1], k[2])
            um = ((hp.bu + hp.su[0] * kk[0]) + hp.su[1] * kk[1]) + hp.su[2] * kk[2]
            vm = ((hp.bv + hp.sv[0] * kk[0]) + hp.sv[1] * kk[1]) + hp.sv[2] * kk[2]
            limit = ((hp.zb + hp.sw[0] * kk[0]) + hp.sw[1] * kk[1]) + hp.sw[2] * kk[2]
            # floor on the conversion unit (one instruction) rather than floor_small's
            # four adds: with two pixels a thread the issue slots are the scarcer resource
            x0 = wp.floor(um)
            y0 = wp.floor(vm)
            wx = um - x0
            wy = vm - y0
            j = int(y0 * ftw + x0)
            z00 = wp.tile_extract(tile, j)
            z01 = wp.tile_extract(tile, j + 1)
            z10 = wp.tile_extract(tile, j + tw)
            z11 = wp.tile_extract(tile, j + tw + 1)
            top = z00 + (z01 - z00) * wx
            zs = top + ((z10 + (z11 - z10) * wx) - top) * wy
            weight = float(0.0)
            if zs <= limit:
                weight = 1.0
                dz = wp.abs(hp.pz - zs)
                if dz > radius:
                    weight = smoothstep01(radius / dz)
            return weight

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
            radius = cam.radius
            for pix in range(lane, pair, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                lyb = ly + TILE_H // 2
                x = bx * TILE_W + lx
                ya = by * TILE_H + ly
                yb = by * TILE_H + lyb
                live_a = x < w and ya < h
                live_b = x < w and yb < h
                if wp.static(masked):
                    live_a = open_if_masked(mask, out, x, ya, live_a)
                    live_b = open_if_masked(mask, out, x, yb, live_b)
                if not (live_a or live_b):
                    continue
                na = clamped_normal(normals, x, ya)
                nb = clamped_normal(normals, x, yb)
                rot = rotation[(ya % 4) * 4 + x % 4]  # yb ≡ ya (mod 4)
                pza = wp.tile_extract(tile, (ly + apron) * tw + lx + apron)
                pzb = wp.tile_extract(tile, (lyb + apron) * tw + lx + apron)
                hpa = hemi_pixel(na, rot, pza, lx, ly, apron, cam)
                hpb = hemi_pixel(nb, rot, pzb, lx, lyb, apron, cam)
                ta = float(0.0)
                tb = float(0.0)
                pairs = count // 2
                for i2 in range(pairs):
                    for u in range(2):
                        k = wp.tile_extract(table, 2 * i2 + u)
                        ta += sample(tile, k, hpa, radius)
                        tb += sample(tile, k, hpb, radius)
                if count - 2 * pairs == 1:
                    k = wp.tile_extract(table, count - 1)
                    ta += sample(tile, k, hpa, radius)
                    tb += sample(tile, k, hpb, radius)
                if live_a:
                    out[ya, x] = 1.0 - ta / float(count)
                if live_b:
                    out[yb, x] = 1.0 - tb / float(count)

        return ssao

    return variant(("ssao_fast2", masked, apron, fast_math), build)


# -- v7: one rotation class a warp, the sample table in constant memory ---------------------

#: Largest N whose sample table :func:`ssao_quadclass_kernel` takes as a launch argument
#: (constant memory, 16 bytes a sample, its loop unrolled); a larger N reads the table from
#: shared memory.
PARAM_SAMPLES = 128
#: The same on the CPU, where clang takes minutes to compile 64 unrolled taps.
PARAM_SAMPLES_CPU = 16
#: Bits of :data:`MAGIC` as int32: the bits of x + MAGIC less these are round(x), |x| < 2^22.
MAGIC_BITS = wp.constant(0x4B400000)
SampleVector = wp.types.vector(length=4 * PARAM_SAMPLES, dtype=float)


@wp.struct
class SampleParams:
    """A sample table as a launch argument: sample i's (x, y, z, w) at 4i .. 4i + 3."""

    k: SampleVector


def sample_params(offsets: np.ndarray) -> SampleParams:
    """The (N, 4) float32 sample table (N <= PARAM_SAMPLES) as a :class:`SampleParams`."""
    table = np.zeros(4 * PARAM_SAMPLES, dtype=np.float32)
    table[:offsets.size] = np.asarray(offsets, dtype=np.float32).ravel()
    params = SampleParams()
    params.k = SampleVector(*(float(v) for v in table))
    return params


def quadclass_layout(apron: int) -> tuple[int, int, int, int]:
    """(rows, width, quarter, size) of the quad tile of :func:`ssao_quadclass_kernel`.

    The tile holds the same quads as :func:`quad_layout`'s, ``rows`` × ``width``, with quad
    (r, c) at entry r·4q + (c mod 4)·q + c div 4 (q = ``quarter``, ⌈width/4⌉ rounded up to a
    multiple of 8): the columns of each residue mod 4 side by side, so that taps of pixels
    4 apart in x at the same offset fall in 8 different bank groups. ``size`` adds one entry
    a thread for the fill's spare assignments.
    """
    rows = TILE_H + 2 * apron - 1
    width = TILE_W + 2 * apron
    quarter = -(-width // 32) * 8
    return rows, width, quarter, rows * 4 * quarter + TILE_THREADS


def quadclass_tile_bytes(apron: int, table_in_shared: bool) -> int:
    """Shared memory of :func:`ssao_quadclass_kernel`, bytes."""
    return quadclass_layout(apron)[3] * 16 + (SAMPLE_TILE * 16 if table_in_shared else 0)


def ssao_quadclass_kernel(method: str, masked: bool, apron: int, fast_math: bool,
                          count: int, blocks: int = QUAD_BLOCKS) -> Any:
    """Orthographic SSAO over the quad tile, one rotation class a warp (``wp.launch_tiled``,
    TILE_THREADS threads a block).

    Same contract, padded depth, quad terms and results as :func:`ssao_quad_kernel`. Warp w
    of a block evaluates the pixels of rotation classes w and w + 8: lane a + 8b takes pixel
    (c mod 4 + 4a, c div 4 + 4b) of the 32 × 16 block, so the 8 lanes of a quarter-warp are
    pixels 4 apart in one row, with one rotation. Their taps land at nearby offsets (the
    same offset in SAO, whose taps depend only on the class), which the tile's layout
    (:func:`quadclass_layout`) spreads over the banks. ``count`` > 0 (at most
    PARAM_SAMPLES) compiles the sample count in and reads the table from the ``table``
    launch argument, which lives in constant memory, with the sample loop unrolled;
    ``count`` = 0 reads ``offsets`` from shared memory in a loop. Tap coordinates become tile
    indices from the bits of the rounding's float sum (no conversion instructions).
    ``blocks``: blocks per SM the kernel is compiled for (it caps the registers).
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        rows, width, quarter, size = quadclass_layout(apron)
        row = 4 * quarter
        live = rows * width
        in_params = count > 0

        @wp.func
        def hemi_tap(quad: wp.tile(dtype=wp.vec4, shape=(size,)), kx: float, ky: float,
                     kz: float, hp: HemiPixel, radius2: float, weighted: bool) -> float:
            """4 × the occlusion weight of one tap (4 inside R: see the finish)."""
            tap = hemi_tap_point(hp, kx, ky, kz)
            um = tap[0]
            vm = tap[1]
            limit = tap[2]
            tu = um + MAGIC
            tv = vm + MAGIC
            ix = wp.cast(tu, int) - MAGIC_BITS
            iy = wp.cast(tv, int) - MAGIC_BITS
            wx = um - (tu - MAGIC)
            wy = vm - (tv - MAGIC)
            q = wp.tile_extract(quad, iy * row + (ix & 3) * quarter + (ix >> 2))
            zs = quad_blend(q, wx, wy)
            weight = float(4.0)
            if weighted:
                # u = 2R/max(|Δz|, R) = 2t: 4·smoothstep(t) = u²(3 − u), 4 within R
                u = radius2 / wp.max(wp.abs(hp.pz - zs), 0.5 * radius2)
                weight = (u * u) * (3.0 - u)
            return wp.where(zs <= limit, weight, 0.0)

        @wp.func
        def sao_tap(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k0: float, k1: float,
                    k3: float, bu: float, bv: float, rc: float, rn: float, pzr: float,
                    inv_r: float, coef_a: float, coef_b: float, nz: float,
                    bias_r: float) -> float:
            um = (bu + k0 * rc) - k1 * rn
            vm = (bv + k1 * rc) + k0 * rn
            tu = um + MAGIC
            tv = vm + MAGIC
            ix = wp.cast(tu, int) - MAGIC_BITS
            iy = wp.cast(tv, int) - MAGIC_BITS
            wx = um - (tu - MAGIC)
            wy = vm - (tv - MAGIC)
            q = wp.tile_extract(quad, iy * row + (ix & 3) * quarter + (ix >> 2))
            return sao_tap_term(quad_blend(q, wx, wy), k0, k1, k3, pzr, inv_r, coef_a,
                                coef_b, nz, bias_r)

        options = {**OPTIONS, "fast_math": fast_math, "max_unroll": max(count, 1)}

        @wp.kernel(module="unique", module_options=options,
                   launch_bounds=(TILE_THREADS, blocks))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 table: SampleParams, rotation: wp.array(dtype=wp.vec2), cam: Cam,
                 out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            oy = by * TILE_H
            ox = bx * TILE_W
            quad = wp.tile_zeros(shape=(size,), dtype=wp.vec4, storage="shared")
            threads = wp.block_dim()
            lo = float(3.0e38)
            hi = float(-3.0e38)
            for f in range((live + threads - 1) // threads):
                e = f * threads + lane
                dest = size - TILE_THREADS + lane  # spare assignments land past the quads
                terms = wp.vec4(0.0)
                if e < live:
                    r = e // width
                    c = e - r * width
                    dest = r * row + (c & 3) * quarter + (c >> 2)
                    z00 = padded[oy + r, ox + c]
                    z01 = padded[oy + r, ox + c + 1]
                    z10 = padded[oy + r + 1, ox + c]
                    z11 = padded[oy + r + 1, ox + c + 1]
                    terms = quad_terms(z00, z01, z10, z11)
                    lo = wp.min(lo, wp.min(wp.min(z00, z01), wp.min(z10, z11)))
                    hi = wp.max(hi, wp.max(wp.max(z00, z01), wp.max(z10, z11)))
                quad[dest] = terms  # every thread assigns (the assignment synchronises)
            if wp.static(not in_params):
                shared_table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                            storage="shared", bounds_check=True)
            weighted = True
            if wp.static(hemisphere):
                low = wp.tile_extract(wp.tile_min(wp.tile(lo)), 0)
                high = wp.tile_extract(wp.tile_max(wp.tile(hi)), 0)
                weighted = not (high - low <= cam.radius)
            h = out.shape[0]
            w = out.shape[1]
            runtime_count = offsets.shape[0]
            radius = cam.radius
            inv_r = cam.inv_r
            bias_r = cam.bias_r
            # pixel p = 256j + t of the block is thread t's j-th: warp t div 32 takes
            # classes (t div 32) + 8j (a loop at run time: unrolled, it would double the
            # unrolled sample loops; on the CPU one thread runs the block)
            for pix in range(lane, 2 * TILE_THREADS, threads):
                t = pix % TILE_THREADS
                c = t // 32 + 8 * (pix // TILE_THREADS)
                a = t % 8
                b = (t % 32) // 8
                lx = c % 4 + 4 * a
                ly = c // 4 + 4 * b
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
                    hp = hemi_pixel(n, rot, pz, lx, ly, apron, cam)
                    hp.bu = hp.bu - 0.5
                    hp.bv = hp.bv - 0.5
                    radius2 = 2.0 * radius
                    if wp.static(in_params):
                        if weighted:
                            for i in range(count):
                                total += hemi_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                                  table.k[4 * i + 2], hp, radius2, True)
                        else:
                            for i in range(count):
                                total += hemi_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                                  table.k[4 * i + 2], hp, radius2, False)
                        out[y, x] = 1.0 - total * (0.25 / float(count))
                    else:
                        for i in range(runtime_count):
                            k = wp.tile_extract(shared_table, i)
                            total += hemi_tap(quad, k[0], k[1], k[2], hp, radius2, weighted)
                        out[y, x] = 1.0 - total * (0.25 / float(runtime_count))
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
                    if wp.static(in_params):
                        for i in range(count):
                            total += sao_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                             table.k[4 * i + 3], bu, bv, rc, rn, pzr, inv_r,
                                             coef_a, coef_b, n[2], bias_r)
                    else:
                        for i in range(runtime_count):
                            k = wp.tile_extract(shared_table, i)
                            total += sao_tap(quad, k[0], k[1], k[3], bu, bv, rc, rn, pzr,
                                             inv_r, coef_a, coef_b, n[2], bias_r)
                    out[y, x] = sao_finish(total, cam)

        return ssao

    return variant(("ssao_quadclass", method, masked, apron, fast_math, count, blocks),
                    build)


# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""The SAO-only Warp kernel: class-deinterleaved SAO (one 4×4 rotation class a block region),
with its host-made column map and per-(class, sample) tables."""

from typing import Any

import numpy as np
import warp as wp

from .common import OPTIONS, variant
from .ssao_common import TILE_THREADS, Cam, clamped_normal, open_if_masked, sao_finish

#: Side (pixels) of the block region of :func:`ssao_classes_kernel`: 16 classes × 8 × 8 pixels.
CLASS_TILE = 32
#: Most samples (rounded up to a multiple of 4) the classes kernel keeps in shared memory.
CLASS_SAMPLES = 128
#: Blocks per SM the classes kernel is compiled for (``__launch_bounds__``: caps registers,
#: which the unrolled two-pixel loop would otherwise push past 160).
CLASS_BLOCKS = 3


@wp.func
def class_lane(item: int, bx: int, by: int, stride: int, phase: int, apron: int):  # noqa: ANN201
    """Work item ``item`` (< 512) of block (bx, by) in the classes layout: its rotation class
    (x mod 4 + 4·(y mod 4)), the tile index of its lane's first pixel before the class and
    apron offsets, that pixel's own tile index (its depth), and its x and y (the second pixel
    is 16 rows down). A warp (32 consecutive items) is one class: lane (i, j), i < 8, j < 4,
    takes the pixel (4i + cx, 4j + cy) of the block."""
    cls = item // 32
    q = item - 32 * cls
    i = q % 8
    j = q // 8
    cy = cls // 4
    cx = cls - 4 * cy
    base = 4 * j * stride + i
    xt = cx + apron
    centre = base + (cy + apron) * stride + (xt % 4) * phase + xt // 4
    return cls, base, centre, bx * CLASS_TILE + 4 * i + cx, by * CLASS_TILE + 4 * j + cy


def class_layout(apron: int) -> tuple[int, int, int]:
    """(rows, phase width S, row stride L) of the classes kernel's deinterleaved depth tile.

    Row Y of the tile holds its texels X in phase order: texel X sits at column
    (X mod 4)·S + X div 4, so the lanes of a warp (one rotation class, pixels 4 apart)
    read consecutive words. L = 4S + 2 (≡ 2 mod 4) spreads the warp's four pixel rows over
    distinct banks.
    """
    rows = CLASS_TILE + 2 * apron
    phase = (CLASS_TILE + 2 * apron + 3) // 4
    return rows, phase, 4 * phase + 2


def class_tile_bytes(apron: int, samples: int) -> int:
    """Shared memory of :func:`ssao_classes_kernel` (depth tile, column map, tables), bytes."""
    rows, _, stride = class_layout(apron)
    padded = -(-samples // 4) * 4
    return rows * stride * 4 + stride * 4 + 16 * padded * 40


def class_columns(apron: int) -> np.ndarray:
    """Source column (relative to the block's origin) of each column of the tile."""
    _, phase, stride = class_layout(apron)
    c = np.arange(stride)
    cols = 4 * (c % phase) + c // phase
    cols[c >= 4 * phase] = 0  # the two stride-padding columns (never read)
    return cols.astype(np.int32)


def class_tables(offsets: np.ndarray, rotation: np.ndarray, radius: float, pixel: float,
                 apron: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-(class, sample) constants of the orthographic SAO, float64 math, float32 out.

    ``offsets`` (N, ≥2): the unrotated spiral; ``rotation`` (4, 4, 2). Class c = 4·(y mod 4)
    + x mod 4. Returns, each of 16·NP rows (NP = N rounded up to a multiple of 4):
    bilinear weights over R (w00, w01, w10, w11)/R; (v_x/R, v_y/R, 1 − |v_xy/R|²,
    |v_xy/R|² + 0.01); the tile offsets (c00, c01) of the texels (x0, y0), (x0 + 1, y0)
    relative to the lane's base (rows y0 + 1 are one row stride further). Padding samples
    have 1 − |v_xy|² = −1, so they never contribute.
    """
    _, phase, stride = class_layout(apron)
    count = offsets.shape[0]
    padded = -(-count // 4) * 4
    weights = np.zeros((16, padded, 4))
    screen = np.zeros((16, padded, 4))
    screen[:, :, 2] = -1.0
    screen[:, :, 3] = 1.01
    index = np.zeros((16, padded, 2), dtype=np.int64)
    rs = radius / pixel
    with np.errstate(over="ignore", divide="ignore"):
        inv_r = 1.0 / radius
    a0 = offsets[:, 0].astype(np.float64)
    a1 = offsets[:, 1].astype(np.float64)
    for cls in range(16):
        cy, cx = divmod(cls, 4)
        cos, sin = (float(v) for v in rotation[cy, cx])
        dx = (a0 * cos - a1 * sin) * rs
        dy = (a1 * cos + a0 * sin) * rs
        di = np.floor(dx)
        dj = np.floor(dy)
        wx = dx - di
        wy = dy - dj
        weights[cls, :count] = np.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy,
                                         wx * wy], axis=1) * inv_r
        vx = dx * pixel * inv_r
        vy = dy * pixel * inv_r
        vxy = vx * vx + vy * vy
        screen[cls, :count] = np.stack([vx, vy, 1.0 - vxy, vxy + 0.01], axis=1)
        x0 = (cx + apron + di).astype(np.int64)
        y0 = (cy + apron + dj).astype(np.int64)
        index[cls, :count, 0] = y0 * stride + (x0 % 4) * phase + x0 // 4
        index[cls, :count, 1] = y0 * stride + ((x0 + 1) % 4) * phase + (x0 + 1) // 4
        index[cls, count:] = index[cls, 0]
    # w/R overflows float32 for R < ~1e-38: such samples give v_z = ±inf or NaN, and the
    # kernel's max(·, 0) factors make them contribute 0 (A = 1, as the reference)
    with np.errstate(over="ignore"):
        w32 = weights.reshape(-1, 4).astype(np.float32)
        s32 = screen.reshape(-1, 4).astype(np.float32)
    return w32, s32, index.reshape(-1, 2).astype(np.int32)


def ssao_classes_kernel(masked: bool, apron: int, samples: int, fast_math: bool,
                        threads: int = TILE_THREADS, min_blocks: int = CLASS_BLOCKS,
                        unroll: int = 4) -> Any:
    """Orthographic SAO, deinterleaved by rotation class (launch with ``wp.launch_tiled``).

    For an orthographic camera the SAO tap of sample k is the same screen offset for every
    pixel of a rotation class (x mod 4, y mod 4), so its texel offsets, bilinear weights and
    v_xy come from a per-(class, sample) table made on the host (:func:`class_tables`).
    A block covers CLASS_TILE² pixels; each warp takes one class at a time, lane (i, j)
    (i < 8, j < 4) the pixels (4i + cx, 4j + cy) and (4i + cx, 4j + cy + 16), so the table
    entry is one broadcast for the warp and shared by both pixels. The depth tile is loaded
    deinterleaved (:func:`class_layout`) from the padded depth, so the warp's loads are free
    of bank conflicts. ``samples`` is N rounded up to a multiple of 4; the sample loop is
    unrolled by ``unroll`` (1, 2 or 4), and the kernel is compiled for blocks of
    ``threads`` threads (a divisor of 512), ``min_blocks`` of them per SM.
    """

    def build() -> Any:
        rows, phase, stride = class_layout(apron)
        tsize = rows * stride
        entries = 16 * samples
        half = 16 * stride  # tile offset of the second pixel (16 rows down)

        @wp.func
        def accumulate(total: float, tile: wp.tile(dtype=float, shape=(tsize,)), ja: int,
                       jb: int, wgt: wp.vec4, scr: wp.vec4, pzr: float, n: wp.vec3,
                       bias_r: float) -> float:
            """total + one SAO sample, without a branch.

            max(1 − |v/R|², 0)³ · max((v/R)·n − β/R, 0) / (|v/R|² + 0.01): outside the
            radius the first factor is 0 and the second finite or NaN, which max turns to 0.
            """
            vz = (((wp.tile_extract(tile, ja) * wgt[0] - pzr)
                   + wp.tile_extract(tile, jb) * wgt[1])
                  + wp.tile_extract(tile, ja + stride) * wgt[2]) \
                + wp.tile_extract(tile, jb + stride) * wgt[3]
            vz2 = vz * vz
            fall = wp.max(scr[2] - vz2, 0.0)
            num = ((vz * n[2] - bias_r) + scr[0] * n[0]) + scr[1] * n[1]
            term = wp.max(num / (vz2 + scr[3]), 0.0)
            return total + (fall * fall) * (fall * term)

        @wp.kernel(module="unique", module_options={**OPTIONS, "fast_math": fast_math},
                   launch_bounds=(threads, min_blocks))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), columns: wp.array(dtype=int),
                 weights: wp.array(dtype=wp.vec4), screen: wp.array(dtype=wp.vec4),
                 index: wp.array(dtype=wp.vec2i), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            cols = wp.tile_load(columns, shape=(stride,), offset=(0,), storage="shared",
                                bounds_check=False)
            tile2 = wp.tile_load_indexed(padded, indices=cols, shape=(rows, stride),
                                         offset=(by * CLASS_TILE, bx * CLASS_TILE), axis=1,
                                         storage="shared")
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            wt = wp.tile_load(weights, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            st = wp.tile_load(screen, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            it = wp.tile_load(index, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
            bias_r = cam.bias_r
            inv_r = cam.inv_r
            # work item = (class, lane of a 32-wide warp); any block size covers all 512
            for item in range(lane, 16 * 32, wp.block_dim()):
                cls, base, centre, x, ya = class_lane(item, bx, by, stride, phase, apron)
                yb = ya + 16
                live_a = x < w and ya < h
                live_b = x < w and yb < h
                if wp.static(masked):
                    live_a = open_if_masked(mask, out, x, ya, live_a)
                    live_b = open_if_masked(mask, out, x, yb, live_b)
                if not (live_a or live_b):
                    continue
                na = clamped_normal(normals, x, ya)
                nb = clamped_normal(normals, x, yb)
                pza = wp.tile_extract(tile, centre) * inv_r
                pzb = wp.tile_extract(tile, centre + half) * inv_r
                ta = float(0.0)
                tb = float(0.0)
                row = cls * samples
                # a runtime trip count: a constant one would be unrolled whole by the compiler
                for k4 in range(weights.shape[0] // (16 * unroll)):
                    for u in range(unroll):
                        e = row + unroll * k4 + u
                        wgt = wp.tile_extract(wt, e)
                        scr = wp.tile_extract(st, e)
                        off = wp.tile_extract(it, e)
                        ja = base + off[0]
                        jb = base + off[1]
                        ta = accumulate(ta, tile, ja, jb, wgt, scr, pza, na, bias_r)
                        tb = accumulate(tb, tile, ja + half, jb + half, wgt, scr, pzb, nb,
                                        bias_r)
                if live_a:
                    out[ya, x] = sao_finish(ta, cam)
                if live_b:
                    out[yb, x] = sao_finish(tb, cam)

        return ssao

    return variant(("ssao_classes", masked, apron, samples, fast_math, threads, min_blocks,
                     unroll), build)

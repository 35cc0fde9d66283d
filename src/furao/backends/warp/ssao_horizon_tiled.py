# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""The horizon estimator's tiled Warp kernel (orthographic cameras, CUDA's default): the
column-class kernel of :mod:`.ssao_horizon` over shared-memory tiles, and its launcher.

A block loads its pixels' depth plus an apron into shared memory once, deinterleaved by
column class as SAO's classes kernel does (:func:`furao.backends.warp.ssao_sao.class_layout`),
so every tap of a warp is a conflict-free shared read, and a block reads about 20 depth
values from global memory per pixel it shades (apron 56: a 144 × 146 tile for 1024 pixels)
where the plain kernel reads four per tap, 256 at 64 taps. (No ``from __future__
import annotations`` here: Warp reads the tile shapes of the device functions' annotations.)
"""

import math
from typing import Any

import numpy as np
import warp as wp

from ...params import Camera, SSAOParams
from ...sampling import SampleSet
from ..ssao_setup import class_taps
from . import common as K
from .ssao_common import clamped_normal, open_if_masked, pad_kernel
from .ssao_horizon import higher_slope, slice_terms_ortho, visibility
from .ssao_sao import CLASS_TILE, class_columns, class_lane, class_layout

#: Aprons (pixels) the tiled horizon kernel is compiled for; a longer reach uses the class
#: kernel over global memory.
TILED_APRONS = tuple(range(8, 65, 8))
#: Threads of a tiled block: 16 classes × 32 lanes, two pixels a lane (16 rows apart).
TILED_THREADS = 512


def tiled_apron(camera: Camera, params: SSAOParams) -> int | None:
    """The apron of the tiled horizon kernel (⌈R/px⌉ + 2 rounded up to a compiled apron), or
    None where the reach is past the largest."""
    need = math.ceil(float(params.radius) / camera.pixel_size) + 2
    return next((a for a in TILED_APRONS if a >= need), None)


def tiled_bytes(apron: int, taps: int) -> int:
    """Shared memory of :func:`horizon_tiled_kernel` (depth tile, column map, tables)."""
    rows, _, stride = class_layout(apron)
    return rows * stride * 4 + stride * 4 + 16 * taps * 24


def tiled_tables(params: SSAOParams, camera: Camera, samples: SampleSet, apron: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tiled kernel's tables: per (tile entry, slice, side, step) the tile offsets of the
    tap's cell's first texel and of the texel right of it, relative to the lane's base
    (:func:`furao.backends.warp.ssao_sao.class_layout`), (16·2SM, 2) int32, and (wx, wy,
    R² − |w_xy|², 1/|w_xy|) (16·2SM, 4) float32; per (entry, slice) d_k (16·S, 2)."""
    _, phase, stride = class_layout(apron)
    taps, steps, dirs = class_taps(params, camera, samples)  # (16, S, M, 4), (16, M, 2)
    e, s, m = taps.shape[:3]
    # (16, S, side, M, 2): side +1 then −1
    delta = np.stack([taps[..., 0:2], taps[..., 2:4]], axis=2)
    cells = np.floor(delta)
    frac = delta - cells
    cx = (np.arange(16) % 4).reshape(16, 1, 1, 1)
    cy = (np.arange(16) // 4).reshape(16, 1, 1, 1)
    x0 = cells[..., 0].astype(np.int64) + cx + apron
    y0 = cells[..., 1].astype(np.int64) + cy + apron
    first = y0 * stride + (x0 % 4) * phase + x0 // 4
    right = y0 * stride + ((x0 + 1) % 4) * phase + (x0 + 1) // 4
    offsets = np.stack([first, right], axis=-1).reshape(-1, 2).astype(np.int32)
    step = np.broadcast_to(steps[:, None, None, :, :], (e, s, 2, m, 2))
    with np.errstate(over="ignore"):  # R² past float32 is +inf on purpose: every tap counts
        consts = np.concatenate([frac, step], axis=-1).reshape(-1, 4).astype(np.float32)
    return offsets, consts, dirs.reshape(-1, 2).astype(np.float32)


def horizon_tiled_kernel(masked: bool, apron: int, taps: int) -> Any:
    """The orthographic horizon over shared-memory tiles (launch with ``wp.launch_tiled``).

    A block covers CLASS_TILE² pixels and loads their depth plus ``apron`` from the padded
    depth, deinterleaved by column class (:func:`class_layout`), and the tap tables of its
    ``taps`` = 2·S·M taps a class (:func:`tiled_tables`). Each warp takes one class, lane
    (i, j) (i < 8, j < 4) the pixels (4i + cx, 4j + cy) and (4i + cx, 4j + cy + 16): a
    table entry is one broadcast for the warp and serves both pixels, and the warp's depth
    reads are free of bank conflicts.
    """

    def build() -> Any:
        rows, phase, stride = class_layout(apron)
        tsize = rows * stride
        entries = 16 * taps
        half = 16 * stride

        @wp.func
        def tap(tile: wp.tile(dtype=float, shape=(tsize,)), ja: int, jb: int,
                c: wp.vec4) -> float:
            top = wp.tile_extract(tile, ja) * (1.0 - c[0]) + wp.tile_extract(tile, jb) * c[0]
            bottom = (wp.tile_extract(tile, ja + stride) * (1.0 - c[0])
                      + wp.tile_extract(tile, jb + stride) * c[0])
            return top * (1.0 - c[1]) + bottom * c[1]

        @wp.kernel(module="unique", module_options=K.OPTIONS,
                   launch_bounds=(TILED_THREADS, 2))
        def horizon_tiled(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                          mask: wp.array2d(dtype=wp.uint8), columns: wp.array(dtype=int),
                          offsets: wp.array(dtype=wp.vec2i), consts: wp.array(dtype=wp.vec4),
                          dirs: wp.array(dtype=wp.vec2), slice_count: int, step_count: int,
                          out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            cols = wp.tile_load(columns, shape=(stride,), offset=(0,), storage="shared",
                                bounds_check=False)
            tile2 = wp.tile_load_indexed(padded, indices=cols, shape=(rows, stride),
                                         offset=(by * CLASS_TILE, bx * CLASS_TILE), axis=1,
                                         storage="shared")
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            ot = wp.tile_load(offsets, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            ct = wp.tile_load(consts, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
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
                pza = wp.tile_extract(tile, centre)
                pzb = wp.tile_extract(tile, centre + half)
                num_a = float(0.0)
                den_a = float(0.0)
                num_b = float(0.0)
                den_b = float(0.0)
                for k in range(slice_count):
                    plus_a = float(-wp.inf)
                    minus_a = float(-wp.inf)
                    plus_b = float(-wp.inf)
                    minus_b = float(-wp.inf)
                    row = (cls * slice_count + k) * 2 * step_count
                    for s in range(step_count):
                        o = wp.tile_extract(ot, row + s)
                        c = wp.tile_extract(ct, row + s)
                        ja = base + o[0]
                        jb = base + o[1]
                        plus_a = higher_slope(plus_a, tap(tile, ja, jb, c) - pza, c[2], c[3])
                        plus_b = higher_slope(plus_b, tap(tile, ja + half, jb + half, c) - pzb,
                                              c[2], c[3])
                        o = wp.tile_extract(ot, row + step_count + s)
                        c = wp.tile_extract(ct, row + step_count + s)
                        ja = base + o[0]
                        jb = base + o[1]
                        minus_a = higher_slope(minus_a, tap(tile, ja, jb, c) - pza, c[2], c[3])
                        minus_b = higher_slope(minus_b, tap(tile, ja + half, jb + half, c) - pzb,
                                               c[2], c[3])
                    d = dirs[cls * slice_count + k]
                    terms = slice_terms_ortho(plus_a, minus_a, na, d[0], d[1])
                    num_a += terms[0]
                    den_a += terms[1]
                    terms = slice_terms_ortho(plus_b, minus_b, nb, d[0], d[1])
                    num_b += terms[0]
                    den_b += terms[1]
                if live_a:
                    out[ya, x] = visibility(num_a, den_a)
                if live_b:
                    out[yb, x] = visibility(num_b, den_b)

        return horizon_tiled

    return K.variant(("horizon_tiled", masked, apron, taps), build)


def ssao_horizon_tiled(be: Any, kernel: Any, apron: int, depth: wp.array, normals: wp.array,
                       mask: wp.array | None, camera: Camera, params: SSAOParams,
                       samples: SampleSet, edge: str, out: wp.array) -> None:
    """Launch the tiled ``kernel`` on ``be`` (a WarpBackend): the padded depth, then the
    blocks."""
    h, w = depth.shape
    padded = be._empty(be.padded_shape((h, w), apron))
    be._launch(pad_kernel(edge == "wrap"), tuple(padded.shape), [depth, apron, padded])
    def make() -> tuple[wp.array, ...]:
        offsets, consts, dirs = tiled_tables(params, camera, samples, apron)
        return (wp.array(class_columns(apron), dtype=int, device=be.wp_device),
                wp.array(offsets, dtype=wp.vec2i, device=be.wp_device),
                wp.array(consts, dtype=wp.vec4, device=be.wp_device),
                wp.array(dirs, dtype=wp.vec2, device=be.wp_device))

    key = (float(params.radius), params.steps, float(camera.pixel_size), apron)
    tables = K.per_sample_set(be.horizon_caches["tiled"], key, samples, make)
    grid = (math.ceil(h / CLASS_TILE), math.ceil(w / CLASS_TILE))
    wp.launch_tiled(kernel, dim=grid,
                    inputs=[padded, normals, be.mask_or_dummy(mask), *tables, samples.count,
                            params.steps, out],
                    block_dim=TILED_THREADS, device=be.wp_device)

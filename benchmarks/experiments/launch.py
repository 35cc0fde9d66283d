"""Launchers of the Warp kernel variants in :mod:`warp_kernels` on a product backend's arrays.

Each takes a ``furao.backends.warp.WarpBackend`` (``Backend.impl``) and device arrays shaped
as the backend's own ``*_into`` methods take them.
"""

from __future__ import annotations

import math
from typing import Any

import warp as wp
from warp_kernels import (
    PARAM_SAMPLES,
    PARAM_SAMPLES_CPU,
    SampleParams,
    lab_u8_words_kernel,
    lstar_u8_words_kernel,
    lstar_u8x16_kernel,
    quadclass_tile_bytes,
    sample_params,
    ssao_fast2_kernel,
    ssao_quadclass_kernel,
)

from furao.backends.ssao_setup import sample_rows
from furao.backends.warp.ssao_common import QUAD_BLOCKS, TILE_H, TILE_THREADS, TILE_W, pad_kernel

#: Quadclass sample-table placements: "params" (a launch argument, constant memory, the
#: loop unrolled; N <= PARAM_SAMPLES on CUDA, PARAM_SAMPLES_CPU on the CPU) or "shared".
QUADCLASS_TABLES = ("params", "shared")


def lstar_words(impl: Any, image: wp.array, out: wp.array, *, linear: bool) -> None:
    """L* one pixel a thread, its bytes from whole 32-bit words (n·C a multiple of 4)."""
    h, w, c = image.shape
    n = h * w
    wp.launch(lstar_u8_words_kernel(c), dim=(n,), device=impl.wp_device, inputs=[
        impl.flat_view(image, wp.uint32, n * c // 4), impl.byte_tables[linear],
        impl.flat_view(out, float, n)])


def lstar_x16(impl: Any, image: wp.array, out: wp.array, *, linear: bool) -> None:
    """L* 16 pixels a thread (n a multiple of 16, 16-byte aligned buffers)."""
    h, w, c = image.shape
    n = h * w
    wp.launch(lstar_u8x16_kernel(c), dim=(n // 16,), device=impl.wp_device, inputs=[
        impl.flat_view(image, wp.vec4ui, n * c // 16), impl.byte_tables[linear],
        impl.flat_view(out, wp.vec4, n // 4)])


def lab_words(impl: Any, image: wp.array, lstar: wp.array, ab: wp.array, *,
              linear: bool) -> None:
    """L*a*b* one pixel a thread, its bytes from whole 32-bit words."""
    h, w, c = image.shape
    n = h * w
    wp.launch(lab_u8_words_kernel(c), dim=(n,), device=impl.wp_device, inputs=[
        impl.flat_view(image, wp.uint32, n * c // 4), impl.byte_tables[linear],
        impl.flat_view(lstar, float, n), impl.flat_view(ab, wp.vec2, n)])


def _padded(impl: Any, depth: wp.array, apron: int, edge: str, padded: wp.array | None
            ) -> wp.array:
    shape = impl.padded_shape(tuple(depth.shape), apron)
    if padded is None or tuple(padded.shape) != shape:
        padded = wp.empty(shape, dtype=float, device=impl.wp_device)
    wp.launch(pad_kernel(edge == "wrap"), dim=shape, inputs=[depth, apron, padded],
              device=impl.wp_device)
    return padded


def ssao_fast2(impl: Any, depth: wp.array, normals: wp.array, camera: Any, params: Any,
               samples: Any, edge: str, out: wp.array, padded: wp.array | None = None) -> None:
    """The two-pixels-a-thread hemisphere kernel (orthographic, unmasked)."""
    apron = impl.tiled_apron(camera, params)
    padded = _padded(impl, depth, apron, edge, padded)
    offsets, rotation = impl.sample_arrays(samples)
    h, w = depth.shape
    wp.launch_tiled(ssao_fast2_kernel(False, apron, impl.is_cuda),
                    dim=(math.ceil(h / TILE_H), math.ceil(w / TILE_W)),
                    inputs=[padded, normals, impl.mask_or_dummy(None), offsets, rotation,
                            impl.ssao_struct(camera, params, samples.count), out],
                    block_dim=TILE_THREADS, device=impl.wp_device)


def ssao_quadclass(impl: Any, depth: wp.array, normals: wp.array, camera: Any, params: Any,
                   samples: Any, edge: str, out: wp.array, padded: wp.array | None = None, *,
                   table: str = "params", blocks: int = QUAD_BLOCKS) -> None:
    """The quadclass kernel: one rotation class a warp, the sample table in constant memory
    (``table="params"``, where N allows) or in shared memory (orthographic, unmasked)."""
    if table not in QUADCLASS_TABLES or blocks not in range(1, 9):
        raise ValueError(f"quadclass table {table!r} / blocks {blocks!r}: use one of "
                         f"{QUADCLASS_TABLES} and 1..8")
    apron = impl.tiled_apron(camera, params)
    limit = PARAM_SAMPLES if impl.is_cuda else PARAM_SAMPLES_CPU
    count = params.samples if table == "params" and params.samples <= limit else 0
    if impl.is_cuda and quadclass_tile_bytes(apron, count == 0) + 2048 > int(
            impl.wp_device.max_shared_memory_per_block):
        raise ValueError("the quadclass tile exceeds this device's shared memory")
    padded = _padded(impl, depth, apron, edge, padded)
    offsets, rotation = impl.sample_arrays(samples)
    argument = (sample_params(sample_rows(samples, "alpha_sq_w")) if count
                else SampleParams())
    h, w = depth.shape
    wp.launch_tiled(ssao_quadclass_kernel(params.method, False, apron, impl.is_cuda, count,
                                          blocks),
                    dim=(math.ceil(h / TILE_H), math.ceil(w / TILE_W)),
                    inputs=[padded, normals, impl.mask_or_dummy(None), offsets, argument,
                            rotation, impl.ssao_struct(camera, params, samples.count), out],
                    block_dim=TILE_THREADS, device=impl.wp_device)

"""OpenCL launchers of SPEC stage 5 (``kernels/ssao.cl``): the SSAO kernel choice (the GPU
shape's local-memory tiles or the global-memory kernel, and why), SSAO and the box denoise.

A mixin of :class:`furao.backends.opencl.backend.OpenCLBackend`, which provides the kernel
cache (``kernel``), launches (``_run``), buffers (``_empty``, ``_table``) and the device's
limits (``_fits``, ``local_mem``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from ...params import Camera, SSAOParams
from ...sampling import SampleSet, samples_for
from ..options import OPENCL_SSAO_TILES
from ..ssao_setup import (
    border_margin,
    class_kernel_applies,
    constants,
    sample_rows,
    tap_reach,
)
from .horizon import CPU_TAP_GROUP, ssao_horizon

#: GPU shape: pixel block (and local size) of the tiled SSAO and denoise kernels; 256
#: work-items, which NVIDIA's OpenCL allows for them (it reports 256 as their largest
#: work-group, so a 32 × 16 block would leave them unused).
TILE_W, TILE_H = 32, 8
#: GPU shape, orthographic SSAO: the kernels ``ssao_tile`` may name, in the order "auto"
#: tries them (each where its local memory fits): the quad-term tile with two pixel rows a
#: work-item ("quad2"), with one ("quad"), the texel tile ("texel"), the global kernel.
SSAO_TILES = OPENCL_SSAO_TILES


@dataclass(frozen=True)
class SSAOChoice:
    """The OpenCL SSAO kernel of a launch, and why: "global" (the padded global-memory
    kernel, ``vw`` pixels a work-item) or a GPU-shape tile ("quad2", "quad", "texel")."""

    name: str
    kernel: cl.Kernel
    why: str
    apron: int | None = None
    rows: int = 1
    tile_bytes: int = 0
    table_bytes: int = 0
    vw: int = 1

    def describe(self, method: str) -> str:
        apron = f", apron {self.apron}" if self.apron is not None else ""
        return f"{self.name} kernel ({method}){apron}: {self.why}"


class SSAOLaunchers:
    """SSAO and the denoise of an OpenCL backend (see the module doc)."""

    # provided by OpenCLBackend
    dtype: np.dtype
    vector_width: int
    kernel: Any
    _run: Any
    _empty: Any
    _table: Any
    _fits: Any
    _i: Any
    _r: Any
    _real_array: Any

    if TYPE_CHECKING:  # read-only properties of OpenCLBackend
        @property
        def ssao_tile(self) -> str: ...

        @property
        def _gpu(self) -> bool: ...

    # -- stage 5 -------------------------------------------------------------------------------

    @staticmethod
    def _ssao_defines(camera: Camera, params: SSAOParams, masked: bool, edge: str,
                      vw: int) -> list[str]:
        defines = [f"VW={vw}"]
        if params.method == "sao":
            defines.append("METHOD_SAO")
            if params.power != 1.0:
                defines.append("HAS_POWER")
        if camera.is_perspective:
            defines.append("PERSPECTIVE")
        if masked:
            defines.append("HAS_MASK")
        if edge == "wrap":
            defines.append("EDGE_WRAP")
        return defines

    def ssao_choice(self, camera: Camera, params: SSAOParams, samples: SampleSet, edge: str,
                    masked: bool, shape: tuple[int, int]) -> SSAOChoice:
        """The SSAO kernel a launch with these inputs runs, and why: the GPU shape's
        orthographic tiles in the order of :data:`SSAO_TILES` (or the one asked for), each
        where its depth tile (the block plus the taps' reach) and sample table fit in local
        memory; otherwise the global-memory kernel."""
        h, w = shape
        vw = 1 if self._gpu else self.vector_width
        defines = self._ssao_defines(camera, params, masked, edge, vw)
        if params.method == "horizon":
            return self._horizon_choice(camera, params, defines, vw, shape)
        plain = SSAOChoice("global", self.kernel("ssao", "ssao", *defines), "", vw=vw)
        if not self._gpu:
            return dataclasses.replace(plain, why=f"CPU shape, {vw} pixels a work-item")
        if camera.is_perspective:
            return dataclasses.replace(plain, why="perspective camera")
        reach = tap_reach(camera, params, samples)
        if reach > 4 * (w + h + TILE_W + TILE_H):  # taps far outside the image: no tile
            return dataclasses.replace(plain, why="taps reach far outside the image")
        apron = int(reach)
        size = self.dtype.itemsize
        table = samples.count * 4 * size
        wanted = SSAO_TILES if self.ssao_tile == "auto" else (self.ssao_tile,)
        for kind in wanted:
            if kind == "global":
                return dataclasses.replace(plain, why="asked for")
            rows = 2 if kind == "quad2" else 1
            th = rows * TILE_H + 2 * apron
            if kind == "texel":  # four reads a tap, an odd row stride
                tile = ((TILE_W + 2 * apron) | 1) * th * size
                knl = self.kernel("ssao", "ssao_tile", *defines)
            else:  # one 16-byte read of quad terms a tap
                tile = (TILE_W + 2 * apron) * th * 4 * size
                knl = self.kernel("ssao", "ssao_quad", *defines, "QUAD_TILE",
                                  f"SSAO_ROWS={rows}")
            if self._fits(knl, (TILE_W, TILE_H), tile + table):
                why = ("the first tile that fits local memory" if self.ssao_tile == "auto"
                       else "asked for")
                return SSAOChoice(kind, knl, why, apron=apron, rows=rows, tile_bytes=tile,
                                  table_bytes=table)
        return dataclasses.replace(plain, why="no tile fits local memory")

    def _horizon_choice(self, camera: Camera, params: SSAOParams, defines: list[str], vw: int,
                        shape: tuple[int, int]) -> SSAOChoice:
        """The horizon kernel: the jitter-class kernel with an orthographic camera (where its
        padded planes stay small; on the CPU shape with a vector width above 1), else the
        plain kernel (each program is built only when it is the one chosen)."""
        lanes = f"{vw} pixel(s) a work-item"

        def plain(why: str) -> SSAOChoice:
            return SSAOChoice("horizon", self.kernel("horizon", "horizon", *defines),
                              f"{why}, {lanes}", vw=vw)

        why_not = ("asked for" if self.ssao_tile == "global"
                   else class_kernel_applies(camera, params, shape))
        if why_not:
            return plain(why_not)
        if not self._gpu and vw == 1:
            return plain("CPU shape without vector lanes")
        classes = self.kernel("horizon_classes", "horizon_classes", *defines)
        shape_name = "GPU shape, a work-group one row of one class" if self._gpu else "CPU shape"
        return SSAOChoice("horizon-classes", classes,
                          f"{shape_name}, orthographic: {vw} pixel(s) of one jitter class a "
                          "work-item, contiguous taps", vw=vw)

    def explain_ssao(self, camera: Camera | None, params: SSAOParams, edge: str, masked: bool,
                     shape: tuple[int, int]) -> str:
        """One line naming the SSAO kernel and why, e.g. for ``plan.explain()`` (camera None:
        the texture view's orthographic camera)."""
        return self.ssao_choice(camera or Camera.orthographic(), params, samples_for(params),
                                edge, masked, shape).describe(params.method)

    def ssao(self, depth: cla.Array, normals: cla.Array, mask: cla.Array | None,
             camera: Camera, params: SSAOParams, samples: SampleSet, edge: str) -> cla.Array:
        depth, normals = self._real_array(depth), self._real_array(normals)
        h, w = depth.shape
        choice = self.ssao_choice(camera, params, samples, edge, mask is not None, (h, w))
        if choice.name.startswith("horizon"):
            return ssao_horizon(self, choice, depth, normals, mask, camera, params, samples,
                                edge)
        key = (samples.method, samples.offsets.tobytes(), samples.rotation.tobytes())
        rotation = self._table(("rotation", *key), samples.rotation)
        c = constants(params, samples.count, self.dtype)
        r = self._r
        out = self._empty((h, w))
        m = None if mask is None else mask.data
        if choice.name != "global":
            offsets = self._table(("offsets4", *key),
                                  lambda: sample_rows(samples, "xy_sq_z", np.float64))
            self._run(choice.kernel, (w, -(-h // choice.rows)), depth.data, normals.data, m,
                      offsets.data, rotation.data, self._i(w), self._i(h),
                      self._i(samples.count), r(c.radius), r(c.bias), r(c.intensity),
                      r(c.power), r(c.inv_r), r(c.bias_r), r(camera.pixel_size),
                      self._i(int(choice.apron or 0)), cl.LocalMemory(choice.tile_bytes),
                      cl.LocalMemory(choice.table_bytes), out.data, local=(TILE_W, TILE_H))
            return out
        offsets = self._table(("offsets", *key), samples.offsets)
        reach = border_margin(camera, params, samples, (h, w))
        padded = self._empty((h + 3, w + 3))
        defines = self._ssao_defines(camera, params, mask is not None, edge, choice.vw)
        self._run(self.kernel("ssao", "pad", *defines), (w + 3, h + 3), depth.data, self._i(w),
                  self._i(h), padded.data)
        self._run(choice.kernel, ((w + choice.vw - 1) // choice.vw, h), depth.data,
                  padded.data, normals.data, m, offsets.data,
                  rotation.data, self._i(w), self._i(h), self._i(samples.count),
                  r(c.radius), r(c.bias), r(c.intensity), r(c.power), r(c.inv_r), r(c.bias_r),
                  r(camera.fx), r(camera.fy), r(camera.cx), r(camera.cy), r(camera.near),
                  r(camera.pixel_size), self._i(reach), out.data,
                  local=None if self._gpu else CPU_TAP_GROUP)
        return out

    def denoise(self, ao: cla.Array, mask: cla.Array | None, size: int) -> cla.Array:
        ao = self._real_array(ao)
        h, w = ao.shape
        lo, hi = self._i(size // 2), self._i((size + 1) // 2 - 1)
        masked = ["HAS_MASK"] if mask is not None else []
        m = None if mask is None else mask.data
        if self._gpu:
            knl = self.kernel("ssao", "box_tile", *masked)
            plane = (TILE_W + size - 1) * (TILE_H + size - 1) * self.dtype.itemsize
            second = plane if mask is not None else self.dtype.itemsize
            if self._fits(knl, (TILE_W, TILE_H), plane + second):
                out = self._empty((h, w))
                self._run(knl, (w, h), ao.data, m, self._i(w), self._i(h), lo, hi,
                          cl.LocalMemory(plane), cl.LocalMemory(second), out.data,
                          local=(TILE_W, TILE_H))
                return out
        num, den, out = self._empty((h, w)), self._empty((h, w)), self._empty((h, w))
        self._run(self.kernel("ssao", "box_rows", *masked), (w, h), ao.data, m, self._i(w),
                  self._i(h), lo, hi, num.data, den.data)
        self._run(self.kernel("ssao", "box_cols", *masked), (w, h), num.data, den.data, m,
                  self._i(w), self._i(h), lo, hi, out.data)
        return out


"""The Warp backend class: data movement and one launcher per SPEC stage.

Kernels come from the stage modules beside this one; which SSAO kernel runs is
:func:`furao.backends.warp.choice.choose_ssao`'s answer. Tuning is a frozen
:class:`~furao.backends.options.WarpOptions` given at creation, never state changed later.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import warp as wp

from ...colour import byte_decode_table
from ...params import Camera, PhongComposite, SSAOParams
from ...sampling import SampleSet
from ..options import WarpOptions
from ..ssao_setup import constants, sample_rows
from . import colour as kc
from . import screen as ks
from . import strand
from . import texture as kt
from .choice import Device, Request, SSAOChoice, choose_ssao, tiled_apron
from .common import cached, per_sample_set
from .ssao_common import TILE_H, TILE_THREADS, TILE_W, Cam, pad_kernel
from .ssao_horizon import ssao_horizon, ssao_horizon_classes
from .ssao_horizon_tiled import ssao_horizon_tiled
from .ssao_quad import quad_plane_kernel
from .ssao_sao import CLASS_TILE, class_columns, class_tables

_DTYPES: dict[str, Any] = {"uint8": wp.uint8, "uint16": wp.uint16, "float32": wp.float32}
_SCALES = {"uint8": 255.0, "uint16": 65535.0, "float32": 1.0}


def _np_dtype(array: wp.array) -> str:
    return np.dtype(wp.dtype_to_numpy(array.dtype)).name


class WarpBackend:
    """Every SPEC stage as Warp kernels on one Warp device, float32."""

    precision = "float32"
    dtype = np.dtype(np.float32)

    def __init__(self, device: str, options: WarpOptions | None = None) -> None:
        self.options = WarpOptions() if options is None else options
        self.wp_device = wp.get_device(device)
        self.name = f"warp:{self.wp_device.alias}"
        self.device = f"{self.wp_device.name} ({self.wp_device.alias}, Warp {wp.__version__})"
        self.is_cuda = self.wp_device.is_cuda
        self._caps = Device(self.is_cuda, int(self.wp_device.max_shared_memory_per_block)
                            if self.is_cuda else None)
        self._dummy_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.wp_device)
        self._dummy_plane = wp.zeros((1, 1), dtype=float, device=self.wp_device)
        self._bounds = wp.zeros(2, dtype=float, device=self.wp_device)
        #: The uint8 decode table (byte → value, float32) of each transfer function.
        self.byte_tables = {lin: wp.array(byte_decode_table(lin).astype(np.float32), dtype=float,
                                    device=self.wp_device)
                      for lin in (False, True)}
        self._taps: dict[bytes, wp.array] = {}
        self._sample_arrays: dict[Any, tuple[SampleSet, Any]] = {}
        self._quad_scratch: dict[tuple[int, int], wp.array] = {}
        self._class_arrays: dict[Any, tuple[SampleSet, Any]] = {}
        #: The horizon kernels' device tap tables, one cache a kernel ("plain", "classes",
        #: "tiled"; :func:`.common.per_sample_set`), freed with the backend.
        self.horizon_caches: dict[str, dict[Any, tuple[SampleSet, Any]]] = {
            "plain": {}, "classes": {}, "tiled": {}}
        self._marks: Any = None

    def device_clock(self) -> Any:
        """CUDA events on the device's stream (see :class:`furao.backends.base.DeviceClock`),
        or None on the CPU (host clock)."""
        if not self.is_cuda:
            return None
        from .clock import CudaClock

        return CudaClock(self.wp_device)

    def frame_capture(self) -> Any:
        """Recording and replaying a frame as a CUDA graph (:mod:`furao.replay`), or None on
        the CPU, where the kernels' own time dwarfs what a replay saves."""
        if not self.is_cuda:
            return None
        from .capture import WarpFrameCapture

        return WarpFrameCapture(self.wp_device)

    def stage_marks(self) -> Any:
        """CUDA events between the pipeline's stages (see
        :class:`furao.backends.base.StageMarks`), or None on the CPU (host clock)."""
        if not self.is_cuda:
            return None
        if self._marks is None:
            from .clock import CudaMarks

            self._marks = CudaMarks(self.wp_device)
        return self._marks

    # -- data movement -------------------------------------------------------------------

    def to_device(self, host: np.ndarray) -> wp.array:
        host = np.ascontiguousarray(host)
        if host.dtype == np.float64:
            host = host.astype(np.float32)
        if host.dtype == np.bool_:
            host = host.astype(np.uint8)
        return wp.array(host, dtype=wp.dtype_from_numpy(host.dtype), device=self.wp_device)

    def to_numpy(self, array: wp.array) -> np.ndarray:
        host = array.numpy()  # on the CPU a view of the array's own memory
        return host.copy() if self.wp_device.is_cpu else host

    def from_native(self, obj: object) -> wp.array | None:
        """Adopt a ``wp.array`` of this device, or (zero-copy) a CUDA-array-interface or DLPack
        array on this device, of dtype float32, uint8 or uint16; anything else gives None."""
        if isinstance(obj, np.ndarray):
            return None
        arr: wp.array | None = None
        if isinstance(obj, wp.array):
            arr = obj
        elif self.is_cuda and hasattr(obj, "__cuda_array_interface__"):
            try:
                arr = wp.array(obj, device=self.wp_device)
            except (TypeError, ValueError, RuntimeError):
                arr = None
        elif hasattr(obj, "__dlpack__"):
            try:
                arr = wp.from_dlpack(obj)
            except (TypeError, ValueError, RuntimeError, BufferError):
                arr = None
        if arr is None or arr.device != self.wp_device or not arr.is_contiguous:
            return None
        if _np_dtype(arr) not in _DTYPES:
            return None
        return arr

    def synchronize(self) -> None:
        wp.synchronize_device(self.wp_device)

    # -- helpers -------------------------------------------------------------------------

    def _empty(self, shape: tuple[int, ...], dtype: Any = float) -> wp.array:
        return wp.empty(shape, dtype=dtype, device=self.wp_device)

    def _launch(self, kernel: Any, dim: tuple[int, ...], inputs: list[Any]) -> None:
        wp.launch(kernel, dim=dim, inputs=inputs, device=self.wp_device)

    def flat_view(self, array: wp.array, dtype: Any, count: int) -> wp.array:
        """A 1-D view of ``count`` ``dtype`` items over a contiguous array's memory."""
        return wp.array(ptr=array.ptr, dtype=dtype, shape=(count,), device=self.wp_device)

    def mask_or_dummy(self, mask: wp.array | None) -> wp.array:
        """``mask``, or the 1×1 placeholder the kernels take where no pixel is masked."""
        return self._dummy_mask if mask is None else mask

    def _tap_array(self, weights: np.ndarray) -> wp.array:
        padded = kt.padded_taps(weights, self.options.blur_static_taps)
        key = np.asarray(padded, dtype=np.float32).tobytes()
        return cached(self._taps, key,
                      lambda: wp.array(np.frombuffer(key, dtype=np.float32), dtype=float,
                                       device=self.wp_device), 32)

    def sample_arrays(self, samples: SampleSet) -> tuple[wp.array, wp.array]:
        """Device copies of a sample set: offsets as vec4 (SAO: w = α²), rotations as vec2."""
        def make() -> tuple[wp.array, wp.array]:
            offsets = sample_rows(samples, "alpha_sq_w", np.float32)
            rotation = samples.rotation.reshape(16, 2).astype(np.float32)
            return (wp.array(offsets, dtype=wp.vec4, device=self.wp_device),
                    wp.array(rotation, dtype=wp.vec2, device=self.wp_device))

        return per_sample_set(self._sample_arrays, (), samples, make)

    # -- stages 1-3 ------------------------------------------------------------------------

    def lab(self, image: wp.array, *, linear: bool,
            lstar_only: bool) -> tuple[wp.array, wp.array | None]:
        h, w, c = image.shape
        lstar = self._empty((h, w))
        if lstar_only:
            self.lstar_into(image, lstar, linear=linear)
            return lstar, None
        ab = self._empty((h, w, 2))
        self.lab_into(image, lstar, ab, linear=linear)
        return lstar, ab

    def _four_pixel_count(self, image: wp.array, *outs: wp.array) -> int:
        """How many pixels (in row-major order, a multiple of 4) of a uint8 ``image`` the
        4-pixels-a-thread kernels take: all but the last ``n mod 4`` where the image is
        word-aligned and the outputs 16-byte aligned; 0 otherwise."""
        h, w, _ = image.shape
        n = h * w
        if _np_dtype(image) != "uint8" or n < 4 or image.ptr % 4 or \
                any(out.ptr % 16 for out in outs):
            return 0
        return n - n % 4

    def lab_into(self, image: wp.array, lstar: wp.array, ab: wp.array, *,
                 linear: bool) -> None:
        """L* (H, W) and a*b* (H, W, 2) of ``image`` into the given float32 arrays: uint8
        images 4 pixels a thread (the rows holding the last ``n mod 4`` pixels again one a
        thread), other types one a thread."""
        h, w, c = image.shape
        kind = _np_dtype(image)
        four = self._four_pixel_count(image, lstar, ab)
        if four:
            self._launch(kc.lab_u8_kernel(c), (four // 4,), [
                self.flat_view(image, wp.uint32, four * c // 4), self.byte_tables[linear],
                self.flat_view(lstar, wp.vec4, four // 4),
                self.flat_view(ab, wp.vec4, four // 2)])
            if four == h * w:
                return
            first = four // w  # the first row with a pixel the 4-pixel kernel left
            image, lstar, ab = image[first:], lstar[first:], ab[first:]
        kernel = kc.lab_kernel(_DTYPES[kind], _SCALES[kind], c < 3, linear, False,
                               kind == "uint8")
        self._launch(kernel, tuple(lstar.shape), [image, self.byte_tables[linear], lstar, ab])

    def lstar_into(self, image: wp.array, out: wp.array, *, linear: bool) -> None:
        """L* of ``image`` into the (H, W) float32 ``out``: uint8 images 4 pixels a thread
        through a byte → value table (the rows holding the last ``n mod 4`` pixels again one
        a thread, through the same table), other types one a thread."""
        h, w, c = image.shape
        kind = _np_dtype(image)
        four = self._four_pixel_count(image, out)
        if four:
            self._launch(kc.lstar_u8_kernel(c), (four // 4,), [
                self.flat_view(image, wp.uint32, four * c // 4), self.byte_tables[linear],
                self.flat_view(out, wp.vec4, four // 4)])
            if four == h * w:
                return
            first = four // w
            image, out = image[first:], out[first:]
        kernel = kc.lab_kernel(_DTYPES[kind], _SCALES[kind], c < 3, linear, True,
                               kind == "uint8")
        self._launch(kernel, tuple(out.shape), [image, self.byte_tables[linear], out,
                                                self._dummy_plane.reshape((1, 1, 1))])

    def height(self, lstar: wp.array, *, invert: bool, normalize: bool) -> wp.array:
        out = self._empty(tuple(lstar.shape))
        self.height_into(lstar, out, invert=invert, normalize=normalize)
        return out

    def height_into(self, lstar: wp.array, out: wp.array, *, invert: bool,
                    normalize: bool) -> None:
        """h = L*/100 (1 − h, min–max on the device) into ``out``."""
        h, w = lstar.shape
        bounds = self._bounds
        if normalize:
            per_thread = 64
            self._launch(kt.reset_bounds, (1,), [bounds])
            self._launch(kt.height_bounds, (math.ceil(h * w / per_thread),),
                         [lstar.flatten(), int(invert), per_thread, bounds])
        self._launch(kt.height_kernel(invert, normalize), (h, w), [lstar, bounds, out])

    def blur(self, plane: wp.array, weights: np.ndarray, edge: str) -> wp.array:
        shape = tuple(plane.shape)
        out = self._empty(shape)
        self.blur_into(plane, self._tap_array(weights), edge, self._empty(shape), out)
        return out

    def blur_into(self, plane: wp.array, taps: wp.array, edge: str, rows: wp.array,
                  out: wp.array) -> None:
        """Rows pass into ``rows``, columns pass into ``out`` (taps: float32 device array)."""
        h, w = plane.shape
        wrap = edge == "wrap"
        count = taps.shape[0]
        fixed = count if count <= self.options.blur_static_taps else 0
        outs = kt.BLUR_OUTPUTS if fixed else 1
        self._launch(kt.blur_kernel(wrap, False, fixed), (h, -(-w // outs)), [plane, taps, rows])
        self._launch(kt.blur_kernel(wrap, True, fixed), (-(-h // outs), w), [rows, taps, out])

    def tap_array(self, weights: np.ndarray) -> wp.array:
        """The blur taps as a (cached) float32 device array."""
        return self._tap_array(weights)

    def albedo(self, lstar_blurred: wp.array, ab: wp.array) -> wp.array:
        h, w = lstar_blurred.shape
        out = self._empty((h, w, 3))
        self.albedo_into(lstar_blurred, ab, out)
        return out

    def albedo_into(self, lstar_blurred: wp.array, ab: wp.array, out: wp.array) -> None:
        """Linear-RGB albedo (H, W, 3) into ``out``."""
        self._launch(kt.albedo_kernel, tuple(lstar_blurred.shape), [lstar_blurred, ab, out])

    # -- stage 4 ---------------------------------------------------------------------------

    def texture_surface(self, height: wp.array, *, height_scale: float, z0: float,
                        edge: str) -> tuple[wp.array, wp.array]:
        h, w = height.shape
        depth = self._empty((h, w))
        normals = self._empty((h, w, 3))
        self.texture_surface_into(height, depth, normals, height_scale=height_scale, z0=z0,
                                  edge=edge)
        return depth, normals

    def texture_surface_into(self, height: wp.array, depth: wp.array, normals: wp.array, *,
                             height_scale: float, z0: float, edge: str) -> None:
        """Texture-view depth (H, W) and normals (H, W, 3) into the given arrays."""
        self._launch(ks.texture_surface_kernel(edge == "wrap"), tuple(height.shape),
                     [height, float(height_scale), float(z0 - height_scale), depth, normals])

    def sample_uv(self, texture: wp.array, uv: wp.array, mask: wp.array | None, *,
                  uv_scale: float) -> wp.array:
        h, w = uv.shape[:2]
        out = self._empty((h, w, texture.shape[2]))
        self._launch(ks.sample_uv_kernel(mask is not None), (h, w),
                     [texture, uv, self.mask_or_dummy(mask), float(uv_scale), out])
        return out

    def displace(self, depth: wp.array, normals: wp.array, height: wp.array,
                 mask: wp.array | None, *, height_scale: float) -> wp.array:
        h, w = depth.shape
        out = self._empty((h, w))
        self._launch(ks.displace_kernel(mask is not None), (h, w),
                     [depth, normals, height, self.mask_or_dummy(mask), float(height_scale), out])
        return out

    # -- stage 5 ---------------------------------------------------------------------------

    @staticmethod
    def ssao_struct(camera: Camera, params: SSAOParams, count: int) -> Cam:
        """The Cam launch struct of an SSAO launch (the shared host setup, float32)."""
        cam = Cam()
        cam.fx, cam.fy, cam.cx, cam.cy = camera.fx, camera.fy, camera.cx, camera.cy
        cam.near = camera.near
        cam.pixel = camera.pixel_size
        c = constants(params, count, np.float32)
        cam.radius, cam.bias, cam.power = c.radius, c.bias, c.power
        cam.inv_r, cam.bias_r, cam.scale = c.inv_r, c.bias_r, c.scale
        return cam

    def tiled_apron(self, camera: Camera, params: SSAOParams) -> int | None:
        """The apron of the tiled SSAO for this camera and radius, or None (plain kernel)."""
        return tiled_apron(self.options, camera, params)

    def ssao_choice(self, camera: Camera, params: SSAOParams, edge: str, masked: bool,
                    shape: tuple[int, int]) -> SSAOChoice:
        """The SSAO kernel a launch with these inputs runs, and why."""
        return choose_ssao(self._caps, self.options,
                           Request(camera, params, edge, masked, tuple(shape)))  # type: ignore[arg-type]

    def explain_ssao(self, camera: Camera | None, params: SSAOParams, edge: str, masked: bool,
                     shape: tuple[int, int]) -> str:
        """One line naming the SSAO kernel and why, e.g. for ``plan.explain()`` (camera None:
        the texture view's orthographic camera)."""
        return self.ssao_choice(camera or Camera.orthographic(), params, edge, masked,
                                shape).describe(params.method)

    def _class_tables(self, samples: SampleSet, camera: Camera, params: SSAOParams,
                      apron: int) -> tuple[wp.array, ...]:
        """Device copies of the classes kernel's column map and per-(class, sample) tables."""
        def make() -> tuple[wp.array, ...]:
            weights, screen, index = class_tables(samples.offsets, samples.rotation,
                                                  float(params.radius), camera.pixel_size,
                                                  apron)
            return (wp.array(class_columns(apron), dtype=int, device=self.wp_device),
                    wp.array(weights, dtype=wp.vec4, device=self.wp_device),
                    wp.array(screen, dtype=wp.vec4, device=self.wp_device),
                    wp.array(index, dtype=wp.vec2i, device=self.wp_device))

        key = (float(params.radius), float(camera.pixel_size), apron)
        return per_sample_set(self._class_arrays, key, samples, make)

    def ssao(self, depth: wp.array, normals: wp.array, mask: wp.array | None,
             camera: Camera, params: SSAOParams, samples: SampleSet, edge: str) -> wp.array:
        out = self._empty(tuple(depth.shape))
        self.ssao_into(depth, normals, mask, camera, params, samples, edge, out)
        return out

    def ssao_into(self, depth: wp.array, normals: wp.array, mask: wp.array | None,
                  camera: Camera, params: SSAOParams, samples: SampleSet, edge: str,
                  out: wp.array, padded: wp.array | None = None) -> None:
        """Raw A into ``out``; ``padded`` is an optional scratch buffer for the tiled kernels
        (shape from :meth:`padded_shape`), allocated here when not given."""
        h, w = depth.shape
        choice = self.ssao_choice(camera, params, edge, mask is not None, (h, w))
        if choice.launch == "horizon":
            ssao_horizon(self, choice.kernel, depth, normals, mask, camera, params, samples, out)
            return
        if choice.launch == "horizon-tiled":
            ssao_horizon_tiled(self, choice.kernel, int(choice.apron or 0), depth, normals,
                               mask, camera, params, samples, edge, out)
            return
        if choice.launch == "horizon-classes":
            ssao_horizon_classes(self, choice.kernel, depth, normals, mask, camera, params,
                                 samples, edge, out)
            return
        offsets, rotation = self.sample_arrays(samples)
        cam = self.ssao_struct(camera, params, samples.count)
        m = self.mask_or_dummy(mask)
        if choice.launch == "perspective":
            # kept per size: 16 bytes a texel, rewritten by every call
            quads = cached(self._quad_scratch, (h, w),
                           lambda: wp.empty((h + 1, w + 1), dtype=wp.vec4,
                                            device=self.wp_device), 4)
            self._launch(quad_plane_kernel(), (h + 1, w + 1), [depth, quads])
            self._launch(choice.kernel, (h, w), [depth, quads.flatten(), normals, m, offsets,
                                                 rotation, cam, out])
            return
        if choice.launch == "plain":
            self._launch(choice.kernel, (h, w), [depth, normals, m, offsets, rotation, cam,
                                                 out])
            return
        apron = int(choice.apron)  # type: ignore[arg-type]
        shape = self.padded_shape((h, w), apron)
        if padded is None or tuple(padded.shape) != shape:
            padded = self._empty(shape)
        self._launch(pad_kernel(edge == "wrap"), shape, [depth, apron, padded])
        if choice.launch == "classes":
            cols, weights, screen, index = self._class_tables(samples, camera, params, apron)
            threads = self.options.classes_config[0] if self.options.classes_config else (
                512 if self.is_cuda else TILE_THREADS)
            grid = (math.ceil(h / CLASS_TILE), math.ceil(w / CLASS_TILE))
            wp.launch_tiled(choice.kernel, dim=grid,
                            inputs=[padded, normals, m, cols, weights, screen, index, cam, out],
                            block_dim=threads, device=self.wp_device)
            return
        grid = (math.ceil(h / TILE_H), math.ceil(w / TILE_W))
        wp.launch_tiled(choice.kernel, dim=grid,
                        inputs=[padded, normals, m, offsets, rotation, cam, out],
                        block_dim=TILE_THREADS, device=self.wp_device)

    @staticmethod
    def padded_shape(shape: tuple[int, int], apron: int) -> tuple[int, int]:
        """Padded depth of the tiled SSAO: whole tiles, the apron on each side and one more
        column (the fast kernel's odd row stride)."""
        h, w = shape
        return (math.ceil(h / TILE_H) * TILE_H + 2 * apron,
                math.ceil(w / TILE_W) * TILE_W + 2 * apron + 1)

    def denoise(self, ao: wp.array, mask: wp.array | None, size: int) -> wp.array:
        out = self._empty(tuple(ao.shape))
        self.denoise_into(ao, mask, size, out)
        return out

    def denoise_into(self, ao: wp.array, mask: wp.array | None, size: int,
                     out: wp.array) -> None:
        """size×size masked box average of ``ao`` into ``out``."""
        fixed = size if mask is None and size <= self.options.denoise_static_size else 0
        self._launch(ks.denoise_kernel(mask is not None, fixed), tuple(ao.shape),
                     [ao, self.mask_or_dummy(mask), int(size), out])

    # -- stage 6 ---------------------------------------------------------------------------

    def composite(self, albedo: wp.array, ao: wp.array | None, normals: wp.array,
                  depth: wp.array, mask: wp.array | None, camera: Camera,
                  phong: PhongComposite) -> wp.array:
        h, w = albedo.shape[:2]
        out = self._empty((h, w, 3))
        self.composite_into(albedo, ao, normals, depth, mask, camera, phong, out)
        return out

    def composite_into(self, albedo: wp.array, ao: wp.array | None, normals: wp.array,
                       depth: wp.array, mask: wp.array | None, camera: Camera,
                       phong: PhongComposite, out: wp.array) -> None:
        """Phong → sRGB (H, W, 3) into ``out``."""
        h, w = albedo.shape[:2]
        ph = ks.Phong()
        ph.ka, ph.kd, ph.ks, ph.shininess = phong.ka, phong.kd, phong.ks, phong.shininess
        ph.light = wp.vec3(*phong.light_dir)
        ph.light_colour = wp.vec3(*phong.light_color)
        ph.background = wp.vec3(*phong.background)
        ph.fx, ph.fy, ph.cx, ph.cy = camera.fx, camera.fy, camera.cx, camera.cy
        kernel = ks.composite_kernel(ao is not None, phong.ks > 0.0, camera.is_perspective,
                                    mask is not None)
        self._launch(kernel, (h, w), [albedo, self._dummy_plane if ao is None else ao,
                                      normals, depth, self.mask_or_dummy(mask), ph, out])

    # -- fur direction and strand shading (kernels in strand.py) -------------------------------

    def structure_products(self, plane: wp.array,
                           edge: str) -> tuple[wp.array, wp.array, wp.array]:
        return strand.structure_products(self, plane, edge)

    def orientation(self, jxx: wp.array, jxy: wp.array, jyy: wp.array) -> wp.array:
        return strand.orientation(self, jxx, jxy, jyy)

    def strand_composite(self, albedo: wp.array, ao: wp.array | None, normals: wp.array,
                         depth: wp.array, mask: wp.array | None, camera: Camera,
                         phong: PhongComposite, direction: wp.array) -> wp.array:
        return strand.strand_composite(self, albedo, ao, normals, depth, mask, camera,
                                       phong, direction)

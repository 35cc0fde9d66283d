"""The Warp backend: every SPEC stage as NVIDIA Warp kernels, float32, on CUDA or the CPU.

Names: ``"warp:cuda:N"`` (one per CUDA device) and ``"warp:cpu"``. Device arrays are
``wp.array`` and stay on the device between stages. Warp is initialised on the first
:func:`devices` / :func:`create` call, quietly; set ``FURAO_WARP_CACHE`` to choose the kernel
cache directory (read once, before Warp initialises). Warp runs CPU kernels on one thread, so
"warp:cpu" is a correctness and portability backend, not a fast one.

The kernels live in :mod:`furao.backends.warp_kernels`; this module launches them.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import warp as wp

from ..params import Camera, PhongComposite, SSAOParams
from ..sampling import SampleSet
from ..validation import FuraoError
from . import DeviceInfo
from . import warp_kernels as K

#: Environment variable naming Warp's kernel cache directory.
CACHE_ENV = "FURAO_WARP_CACHE"
#: Environment variable choosing the SSAO kernel variant (see :data:`SSAO_VARIANTS`).
SSAO_ENV = "FURAO_WARP_SSAO"
#: SSAO kernel variants: "auto" (the default, the fastest measured: the quad kernel for the
#: hemisphere, the class-deinterleaved kernel for SAO; perspective cameras with clamp edges
#: read clamped quad terms from global memory), "fast" (the
#: fast tiled kernel for both), "tiled" (the first tiled kernel), "plain" (global memory, any
#: camera), "classes" (the class-deinterleaved SAO kernel and the two-pixel hemisphere
#: kernel), "quad" (the tile of centred bilinear terms, both estimators), "quadclass" (the
#: quad tile with one rotation class a warp and the sample table in constant memory, both
#: estimators); each falls back to "fast", then "plain", where it does not apply.
SSAO_VARIANTS = ("auto", "fast", "tiled", "plain", "classes", "quad", "quadclass")
#: Where the quadclass kernel reads its sample table: "params" (a launch argument, in
#: constant memory, the loop unrolled; N <= PARAM_SAMPLES on CUDA, N <= PARAM_SAMPLES_CPU
#: on the CPU, whose compiler takes minutes over 64 unrolled taps; else "shared") or
#: "shared".
QUADCLASS_TABLES = ("params", "shared")
#: Rank of the CUDA and CPU devices in the registry's "fastest available" order.
RANK_CUDA = 0
RANK_CPU = 40

_init_lock = threading.Lock()
_initialised = False
#: What Warp's native code prints on a machine without a CUDA driver: expected there (the
#: registry simply lists no CUDA device), so it is not shown.
NO_DRIVER_LINE = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"


@contextlib.contextmanager
def _without_no_driver_warning() -> Iterator[None]:
    """Capture file descriptor 2 around Warp's start; pass on everything but the no-driver line."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (embedded, captured)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), fd)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode(errors="replace")
            kept = [line for line in text.splitlines(keepends=True)
                    if not line.startswith(NO_DRIVER_LINE)]
            if kept:
                sys.stderr.write("".join(kept))


def init() -> None:
    """Initialise Warp once, quietly, honouring ``FURAO_WARP_CACHE`` for the kernel cache."""
    global _initialised
    with _init_lock:
        if _initialised:
            return
        # quiet: no greeting and no per-module compile lines (log_level since Warp 1.19,
        # quiet before it)
        if hasattr(wp, "LOG_ERROR"):
            wp.config.log_level = wp.LOG_ERROR
        else:
            wp.config.quiet = True
        cache = os.environ.get(CACHE_ENV)
        if cache:
            wp.config.kernel_cache_dir = os.path.abspath(os.path.expanduser(cache))
        with _without_no_driver_warning():
            wp.init()
        _initialised = True


def devices() -> list[DeviceInfo]:
    """"warp:cpu" always, plus one "warp:cuda:N" per CUDA device Warp finds."""
    init()
    infos = []
    for dev in wp.get_cuda_devices():
        infos.append(DeviceInfo(name=f"warp:{dev.alias}", available=True,
                                description=f"Warp {wp.__version__} on {dev.name} ({dev.alias})",
                                rank=RANK_CUDA, precisions=("float32",)))
    infos.append(DeviceInfo(name="warp:cpu", available=True,
                            description=f"Warp {wp.__version__} on the host CPU (one thread)",
                            rank=RANK_CPU, precisions=("float32",)))
    return infos


def create(name: str, precision: str) -> WarpBackend:
    """The backend for ``name`` ("warp", "warp:cpu", "warp:cuda", "warp:cuda:N")."""
    if precision != "float32":
        raise FuraoError(f"the Warp backend computes in float32 only, not {precision!r}: "
                         "use precision='float32', or the 'numpy' backend for float64")
    init()
    device = name.split(":", 1)[1] if ":" in name else ""
    if device in ("", "cuda"):
        cuda = wp.get_cuda_devices()
        if device == "cuda" and not cuda:
            raise FuraoError(f"backend {name!r}: Warp finds no CUDA device on this machine")
        device = cuda[0].alias if cuda else "cpu"
    known = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    if device not in known:
        raise FuraoError(f"unknown Warp device {name!r}: this machine has "
                         + ", ".join("warp:" + k for k in known))
    return WarpBackend(device)


def ssao_variant_from_env() -> str:
    """The SSAO variant named by ``FURAO_WARP_SSAO`` ("auto" when unset)."""
    variant = os.environ.get(SSAO_ENV, "auto").strip().lower() or "auto"
    if variant not in SSAO_VARIANTS:
        raise FuraoError(f"{SSAO_ENV}={variant!r} is not an SSAO variant: use one of "
                         + ", ".join(SSAO_VARIANTS))
    return variant


_DTYPES: dict[str, Any] = {"uint8": wp.uint8, "uint16": wp.uint16, "float32": wp.float32}
_SCALES = {"uint8": 255.0, "uint16": 65535.0, "float32": 1.0}


def _np_dtype(array: wp.array) -> str:
    return np.dtype(wp.dtype_to_numpy(array.dtype)).name


def _pixels_a_thread(vectorised: bool | int, allowed: tuple[int, ...]) -> int:
    """Pixels a thread that ``vectorised`` asks of a uint8 colour kernel: True is the
    default (4), False the one-pixel kernel of byte loads (0)."""
    if vectorised is True or vectorised is False:
        return 4 if vectorised else 0
    if type(vectorised) is not int or vectorised not in allowed[1:]:
        raise FuraoError(f"vectorised={vectorised!r}: use True, False or one of "
                         f"{', '.join(map(str, allowed[1:]))} (pixels a thread)")
    return vectorised


class WarpBackend:
    """Every SPEC stage as Warp kernels on one Warp device, float32."""

    precision = "float32"
    dtype = np.dtype(np.float32)

    def __init__(self, device: str) -> None:
        self.wp_device = wp.get_device(device)
        self.name = f"warp:{self.wp_device.alias}"
        self.device = f"{self.wp_device.name} ({self.wp_device.alias}, Warp {wp.__version__})"
        self.is_cuda = self.wp_device.is_cuda
        self._dummy_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.wp_device)
        self._dummy_plane = wp.zeros((1, 1), dtype=float, device=self.wp_device)
        self._bounds = wp.zeros(2, dtype=float, device=self.wp_device)
        self._luts = {lin: wp.array(K.srgb_lut(lin), dtype=float, device=self.wp_device)
                      for lin in (False, True)}
        self._taps: dict[bytes, wp.array] = {}
        #: Blur passes of at most this many taps run a kernel compiled for their count (one
        #: per radius, the tap loop unrolled); longer ones, or all with 0, loop at run time.
        self.blur_static_taps = K.BLUR_STATIC_TAPS
        #: Unmasked denoise boxes of at most this size run a kernel compiled for it (0: none).
        self.denoise_static_size = K.DENOISE_STATIC_SIZE
        self._sample_arrays: dict[int, tuple[SampleSet, wp.array, wp.array]] = {}
        self._sample_params: dict[int, tuple[SampleSet, K.SampleParams]] = {}
        self._no_params = K.SampleParams()
        #: Channels (of R, G, B) the 4-pixel uint8 L* kernel decodes by arithmetic instead of
        #: its byte table (0..3; 0: all by the table).
        self.lstar_arithmetic = 0
        #: Where the quadclass kernel reads its samples, one of :data:`QUADCLASS_TABLES`.
        self.quadclass_table = "params"
        #: Blocks per SM the quadclass kernel is compiled for (1..8; it caps its registers).
        self.quadclass_blocks = K.QUAD_BLOCKS
        #: SSAO kernel choice, one of :data:`SSAO_VARIANTS` (default from ``FURAO_WARP_SSAO``).
        self.ssao_variant = ssao_variant_from_env()
        self._quad_scratch: dict[tuple[int, int], wp.array] = {}
        self._classes_config: tuple[int, int, int] = (
            (512, 1, 4) if self.is_cuda else (K.TILE_THREADS, K.CLASS_BLOCKS, 4))
        self._class_arrays: dict[tuple[Any, ...], tuple[wp.array, ...]] = {}

    # -- data movement -------------------------------------------------------------------

    def to_device(self, host: np.ndarray) -> wp.array:
        host = np.ascontiguousarray(host)
        if host.dtype == np.float64:
            host = host.astype(np.float32)
        if host.dtype == np.bool_:
            host = host.astype(np.uint8)
        return wp.array(host, dtype=wp.dtype_from_numpy(host.dtype), device=self.wp_device)

    def to_numpy(self, array: wp.array) -> np.ndarray:
        return array.numpy()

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

    def _flat(self, array: wp.array, dtype: Any, count: int) -> wp.array:
        """A 1-D view of ``count`` ``dtype`` items over a contiguous array's memory."""
        return wp.array(ptr=array.ptr, dtype=dtype, shape=(count,), device=self.wp_device)

    def _mask(self, mask: wp.array | None) -> wp.array:
        return self._dummy_mask if mask is None else mask

    def _tap_array(self, weights: np.ndarray) -> wp.array:
        key = np.asarray(weights, dtype=np.float32).tobytes()
        taps = self._taps.get(key)
        if taps is None:
            if len(self._taps) > 32:
                self._taps.clear()
            taps = wp.array(np.frombuffer(key, dtype=np.float32), dtype=float,
                            device=self.wp_device)
            self._taps[key] = taps
        return taps

    def _samples(self, samples: SampleSet) -> tuple[wp.array, wp.array]:
        """Device copies of a sample set: offsets as vec4 (w = 0), rotations as vec2."""
        hit = self._sample_arrays.get(id(samples))
        if hit is not None and hit[0] is samples:
            return hit[1], hit[2]
        offsets = self._offset_rows(samples)
        rotation = samples.rotation.reshape(16, 2).astype(np.float32)
        dev = (wp.array(offsets, dtype=wp.vec4, device=self.wp_device),
               wp.array(rotation, dtype=wp.vec2, device=self.wp_device))
        if len(self._sample_arrays) > 16:
            self._sample_arrays.clear()
        self._sample_arrays[id(samples)] = (samples, *dev)
        return dev

    @staticmethod
    def _offset_rows(samples: SampleSet) -> np.ndarray:
        """A sample set's offsets as (N, 4) float32 rows (w = 0; SAO: α², for |v_xy|²)."""
        offsets = np.zeros((samples.count, 4), dtype=np.float32)
        offsets[:, :3] = samples.offsets
        if samples.method == "sao":
            offsets[:, 3] = samples.offsets[:, 2] ** 2
        return offsets

    def _params_table(self, samples: SampleSet) -> K.SampleParams:
        """A sample set as the quadclass kernel's launch argument (N <= PARAM_SAMPLES)."""
        hit = self._sample_params.get(id(samples))
        if hit is not None and hit[0] is samples:
            return hit[1]
        table = K.sample_params(self._offset_rows(samples))
        if len(self._sample_params) > 16:
            self._sample_params.clear()
        self._sample_params[id(samples)] = (samples, table)
        return table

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

    def lab_into(self, image: wp.array, lstar: wp.array, ab: wp.array, *,
                 linear: bool, vectorised: bool | int = True) -> None:
        """L* (H, W) and a*b* (H, W, 2) of ``image`` into the given float32 arrays.

        uint8 images take the 4-pixels-a-thread kernel where the pixel count and the
        buffers' alignment allow it (``vectorised=1``: one pixel a thread from whole words;
        False: the one-pixel-a-thread kernel of byte loads). A kernel the image does not
        allow falls back to the one of byte loads.
        """
        h, w, c = image.shape
        n = h * w
        kind = _np_dtype(image)
        lut = kind == "uint8"
        per_thread = _pixels_a_thread(vectorised, (0, 1, 4))
        if per_thread == 1 and lut and n * c % 4 == 0 and image.ptr % 4 == 0:
            self._launch(K.lab_u8_words_kernel(c), (n,), [
                self._flat(image, wp.uint32, n * c // 4), self._luts[linear],
                self._flat(lstar, float, n), self._flat(ab, wp.vec2, n)])
            return
        if (per_thread == 4 and lut and n % 4 == 0 and image.ptr % 4 == 0
                and lstar.ptr % 16 == 0 and ab.ptr % 16 == 0):
            self._launch(K.lab_u8_kernel(c), (n // 4,), [
                self._flat(image, wp.uint32, n * c // 4), self._luts[linear],
                self._flat(lstar, wp.vec4, n // 4), self._flat(ab, wp.vec4, n // 2)])
            return
        kernel = K.lab_kernel(_DTYPES[kind], _SCALES[kind], c < 3, linear, False, lut)
        self._launch(kernel, (h, w), [image, self._luts[linear], lstar, ab])

    def lstar_into(self, image: wp.array, out: wp.array, *, linear: bool,
                   vectorised: bool | int = True) -> None:
        """L* of ``image`` into the (H, W) float32 ``out``.

        uint8 images take a vectorised kernel (a byte → value table for the decode, 4 pixels
        a thread) where the pixel count and the buffers' alignment allow it. ``vectorised``
        picks the kernel for benchmarks: True or 4 (that one), 16 (16 pixels a thread), 1
        (one pixel a thread from whole words), or False (the one-pixel-a-thread kernel of
        byte loads, the reference peer, also taken where the image does not allow the one
        asked for).
        """
        h, w, c = image.shape
        n = h * w
        kind = _np_dtype(image)
        per_thread = _pixels_a_thread(vectorised, (0, 1, 4, 16))
        if self.lstar_arithmetic not in (0, 1, 2, 3):
            raise FuraoError(f"lstar_arithmetic {self.lstar_arithmetic!r}: use 0..3")
        width = 0
        if kind == "uint8" and out.ptr % 16 == 0:
            if per_thread == 16 and n % 16 == 0 and image.ptr % 16 == 0:
                width = 16
            elif per_thread == 4 and n % 4 == 0 and image.ptr % 4 == 0:
                width = 4
            elif per_thread == 1 and n * c % 4 == 0 and image.ptr % 4 == 0:
                width = 1
        if width == 1:
            self._launch(K.lstar_u8_words_kernel(c), (n,), [
                self._flat(image, wp.uint32, n * c // 4), self._luts[linear],
                self._flat(out, float, n)])
        elif width == 16:
            self._launch(K.lstar_u8x16_kernel(c), (n // 16,), [
                self._flat(image, wp.vec4ui, n * c // 16), self._luts[linear],
                self._flat(out, wp.vec4, n // 4)])
        elif width == 4:
            arithmetic = min(self.lstar_arithmetic, 3 if c >= 3 else 1)
            self._launch(K.lstar_u8_kernel(c, arithmetic, linear), (n // 4,), [
                self._flat(image, wp.uint32, n * c // 4), self._luts[linear],
                self._flat(out, wp.vec4, n // 4)])
        else:
            kernel = K.lab_kernel(_DTYPES[kind], _SCALES[kind], c < 3, linear, True)
            self._launch(kernel, (h, w), [image, self._luts[linear], out,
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
            self._launch(K.reset_bounds, (1,), [bounds])
            self._launch(K.height_bounds, (math.ceil(h * w / per_thread),),
                         [lstar.flatten(), int(invert), per_thread, bounds])
        self._launch(K.height_kernel(invert, normalize), (h, w), [lstar, bounds, out])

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
        fixed = count if count <= self.blur_static_taps else 0
        outs = K.BLUR_OUTPUTS if fixed else 1
        self._launch(K.blur_kernel(wrap, False, fixed), (h, -(-w // outs)), [plane, taps, rows])
        self._launch(K.blur_kernel(wrap, True, fixed), (-(-h // outs), w), [rows, taps, out])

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
        self._launch(K.albedo_kernel, tuple(lstar_blurred.shape), [lstar_blurred, ab, out])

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
        self._launch(K.texture_surface_kernel(edge == "wrap"), tuple(height.shape),
                     [height, float(height_scale), float(z0 - height_scale), depth, normals])

    def sample_uv(self, texture: wp.array, uv: wp.array, mask: wp.array | None, *,
                  uv_scale: float) -> wp.array:
        h, w = uv.shape[:2]
        out = self._empty((h, w, texture.shape[2]))
        self._launch(K.sample_uv_kernel(mask is not None), (h, w),
                     [texture, uv, self._mask(mask), float(uv_scale), out])
        return out

    def displace(self, depth: wp.array, normals: wp.array, height: wp.array,
                 mask: wp.array | None, *, height_scale: float) -> wp.array:
        h, w = depth.shape
        out = self._empty((h, w))
        self._launch(K.displace_kernel(mask is not None), (h, w),
                     [depth, normals, height, self._mask(mask), float(height_scale), out])
        return out

    # -- stage 5 ---------------------------------------------------------------------------

    @staticmethod
    def _cam(camera: Camera, params: SSAOParams, count: int) -> K.Cam:
        cam = K.Cam()
        cam.fx, cam.fy, cam.cx, cam.cy = camera.fx, camera.fy, camera.cx, camera.cy
        cam.near = camera.near
        cam.pixel = camera.pixel_size
        cam.radius = params.radius
        cam.bias = params.bias
        # computed in float64, cast once: SPEC's normalised SAO (v/R) as the NumPy backend
        with np.errstate(over="ignore", divide="ignore"):
            inv_r = np.float32(1.0 / params.radius)
            cam.inv_r = float(inv_r)
            cam.bias_r = float(np.float32(params.bias / params.radius))
            cam.scale = float(np.float32(params.intensity * 5.0 / count) * inv_r)
        cam.power = params.power
        return cam

    def tiled_apron(self, camera: Camera, params: SSAOParams) -> int | None:
        """The apron of the tiled SSAO for this camera and radius, or None (plain kernel)."""
        if self.ssao_variant == "plain" or camera.is_perspective:
            return None
        need = math.ceil(params.radius / camera.pixel_size) + 2
        return next((a for a in K.APRONS if a >= need), None)

    @property
    def classes_config(self) -> tuple[int, int, int]:
        """(threads per block, blocks per SM, sample-loop unroll) of the classes kernel: on
        CUDA 512 threads and no register cap, the fastest of the configurations timed
        (0.222 ms against 0.243 ms for 256 threads, 3 blocks per SM; H100, Full HD)."""
        return self._classes_config

    @classes_config.setter
    def classes_config(self, config: tuple[int, int, int]) -> None:
        threads, blocks, unroll = (int(v) for v in config)
        if threads < 32 or 512 % threads or blocks < 1 or unroll not in (1, 2, 4):
            raise FuraoError(f"classes_config {tuple(config)!r}: threads must divide 512 "
                             "(32..512), blocks per SM be >= 1 and unroll 1, 2 or 4")
        self._classes_config = (threads, blocks, unroll)

    def _shared_fits(self, nbytes: int) -> bool:
        """Whether a block's ``nbytes`` of shared memory fit this device (CPU: always)."""
        if not self.is_cuda:
            return True
        return nbytes + 2048 <= int(self.wp_device.max_shared_memory_per_block)

    def _fast(self, params: SSAOParams) -> bool:
        return (self.ssao_variant in ("auto", "fast", "classes", "quad", "quadclass")
                and params.samples <= K.SAMPLE_TILE)

    def _classes(self, params: SSAOParams, apron: int | None = None) -> bool:
        """Whether the v3 kernels apply (SAO: the class table fits in shared memory).

        "auto" takes the classes kernel for SAO: on CUDA it measured 0.222 ms against the
        quad kernel's 0.240 ms (H100, Full HD, N = 64), and on the CPU, where Warp runs a
        block on one thread, 2.7× faster than the quad kernel. The two-pixel hemisphere
        kernel measured slower than the fast one (0.291 against 0.281 ms), so only
        "classes" asks for it.
        """
        if params.method == "sao":
            wanted = self.ssao_variant in ("classes", "auto")
            return wanted and params.samples <= K.CLASS_SAMPLES and (apron is None or
                                                                   self._shared_fits(
                K.class_tile_bytes(apron, params.samples)))
        return self.ssao_variant == "classes" and params.samples <= K.SAMPLE_TILE

    def _quad(self, params: SSAOParams, apron: int | None = None) -> bool:
        """Whether the quad kernel applies: asked for, or "auto" for the hemisphere (the
        fastest measured, 0.264 against the fast kernel's 0.281 ms on CUDA, and on the
        CPU); SAO where the classes table does not fit. Not where its tile exceeds the
        device's shared memory (the fast kernel's tile is a quarter of it)."""
        return (self.ssao_variant in ("quad", "auto") and self._fast(params)
                and (apron is None or self._shared_fits(K.quad_tile_bytes(apron))))

    def _quadclass_count(self, params: SSAOParams, apron: int) -> int | None:
        """The quadclass kernel's compiled sample count (0: table in shared memory), or None
        where it does not apply (not asked for, or its tile exceeds the device's)."""
        if self.quadclass_table not in QUADCLASS_TABLES:
            raise FuraoError(f"quadclass_table {self.quadclass_table!r}: use one of "
                             + ", ".join(QUADCLASS_TABLES))
        if self.quadclass_blocks not in range(1, 9):
            raise FuraoError(f"quadclass_blocks {self.quadclass_blocks!r}: use 1..8")
        if self.ssao_variant != "quadclass" or not self._fast(params):
            return None
        limit = K.PARAM_SAMPLES if self.is_cuda else K.PARAM_SAMPLES_CPU
        count = (params.samples if self.quadclass_table == "params"
                 and params.samples <= limit else 0)
        if not self._shared_fits(K.quadclass_tile_bytes(apron, count == 0)):
            return None
        return count

    def _quad_perspective(self, params: SSAOParams) -> bool:
        """Whether a perspective camera takes the kernel over clamped texel quads ("auto"
        and "quad"; the mesh frames of docs/scenes.md were measured with it)."""
        return self.ssao_variant in ("auto", "quad")

    def _class_tables(self, samples: SampleSet, camera: Camera, params: SSAOParams,
                      apron: int) -> tuple[wp.array, ...]:
        """Device copies of the classes kernel's column map and per-(class, sample) tables."""
        key = (id(samples), float(params.radius), float(camera.pixel_size), apron)
        hit = self._class_arrays.get(key)
        if hit is not None and hit[0] is samples:
            return hit[1:]
        weights, screen, index = K.class_tables(samples.offsets, samples.rotation,
                                                params.radius, camera.pixel_size, apron)
        dev = (wp.array(K.class_columns(apron), dtype=int, device=self.wp_device),
               wp.array(weights, dtype=wp.vec4, device=self.wp_device),
               wp.array(screen, dtype=wp.vec4, device=self.wp_device),
               wp.array(index, dtype=wp.vec2i, device=self.wp_device))
        if len(self._class_arrays) > 16:
            self._class_arrays.clear()
        self._class_arrays[key] = (samples, *dev)
        return dev

    def ssao(self, depth: wp.array, normals: wp.array, mask: wp.array | None,
             camera: Camera, params: SSAOParams, samples: SampleSet, edge: str) -> wp.array:
        out = self._empty(tuple(depth.shape))
        self.ssao_into(depth, normals, mask, camera, params, samples, edge, out)
        return out

    def ssao_into(self, depth: wp.array, normals: wp.array, mask: wp.array | None,
                  camera: Camera, params: SSAOParams, samples: SampleSet, edge: str,
                  out: wp.array, padded: wp.array | None = None) -> None:
        """Raw A into ``out``; ``padded`` is an optional scratch buffer for the tiled kernel
        (shape from :meth:`padded_shape`), allocated here when not given."""
        if params.method == "horizon":  # horizon AO: its own kernel, in warp_horizon.py
            from . import warp_horizon

            warp_horizon.ssao_horizon(self, depth, normals, mask, camera, params, samples,
                                      edge, out)
            return
        h, w = depth.shape
        offsets, rotation = self._samples(samples)
        cam = self._cam(camera, params, samples.count)
        apron = self.tiled_apron(camera, params)
        wrap = edge == "wrap"
        if (camera.is_perspective and not wrap and self._quad_perspective(params)
                and (h + 1) * (w + 1) <= K.QUAD_PERSPECTIVE_LIMIT):
            quads = self._quad_scratch.get((h, w))
            if quads is None:  # kept per size: 16 bytes a texel, rewritten by every call
                if len(self._quad_scratch) > 4:
                    self._quad_scratch.clear()
                quads = wp.empty((h + 1, w + 1), dtype=wp.vec4, device=self.wp_device)
                self._quad_scratch[(h, w)] = quads
            self._launch(K.quad_plane_kernel(), (h + 1, w + 1), [depth, quads])
            kernel = K.ssao_quad_perspective_kernel(params.method, mask is not None,
                                                    self.is_cuda)
            self._launch(kernel, (h, w), [depth, quads.flatten(), normals, self._mask(mask),
                                          offsets, rotation, cam, out])
            return
        if apron is None:
            kernel = K.ssao_plain_kernel(params.method, camera.is_perspective,
                                         mask is not None, wrap)
            self._launch(kernel, (h, w), [depth, normals, self._mask(mask), offsets, rotation,
                                          cam, out])
            return
        shape = self.padded_shape((h, w), apron)
        if padded is None or tuple(padded.shape) != shape:
            padded = self._empty(shape)
        self._launch(K.pad_kernel(wrap), shape, [depth, apron, padded])
        tables: list[Any] = [offsets]  # the quadclass kernel also takes its launch table
        if self._classes(params, apron):
            if params.method == "sao":
                cols, weights, screen, index = self._class_tables(samples, camera, params,
                                                                  apron)
                threads, min_blocks, unroll = self.classes_config
                kernel = K.ssao_classes_kernel(mask is not None, apron,
                                               weights.shape[0] // 16, self.is_cuda,
                                               threads, min_blocks, unroll)
                grid = (math.ceil(h / K.CLASS_TILE), math.ceil(w / K.CLASS_TILE))
                wp.launch_tiled(kernel, dim=grid,
                                inputs=[padded, normals, self._mask(mask), cols, weights,
                                        screen, index, cam, out],
                                block_dim=threads, device=self.wp_device)
                return
            kernel = K.ssao_fast2_kernel(mask is not None, apron, self.is_cuda)
        elif (count := self._quadclass_count(params, apron)) is not None:
            kernel = K.ssao_quadclass_kernel(params.method, mask is not None, apron,
                                             self.is_cuda, count, self.quadclass_blocks)
            tables.append(self._params_table(samples) if count else self._no_params)
        elif self._quad(params, apron):
            kernel = K.ssao_quad_kernel(params.method, mask is not None, apron, self.is_cuda)
        elif self._fast(params):
            kernel = K.ssao_fast_kernel(params.method, mask is not None, apron, self.is_cuda)
        else:
            kernel = K.ssao_tiled_kernel(params.method, mask is not None, apron)
        grid = (math.ceil(h / K.TILE_H), math.ceil(w / K.TILE_W))
        wp.launch_tiled(kernel, dim=grid, inputs=[padded, normals, self._mask(mask), *tables,
                                                  rotation, cam, out],
                        block_dim=K.TILE_THREADS, device=self.wp_device)

    @staticmethod
    def padded_shape(shape: tuple[int, int], apron: int) -> tuple[int, int]:
        """Padded depth of the tiled SSAO: whole tiles, the apron on each side and one more
        column (the fast kernel's odd row stride)."""
        h, w = shape
        return (math.ceil(h / K.TILE_H) * K.TILE_H + 2 * apron,
                math.ceil(w / K.TILE_W) * K.TILE_W + 2 * apron + 1)

    def denoise(self, ao: wp.array, mask: wp.array | None, size: int) -> wp.array:
        out = self._empty(tuple(ao.shape))
        self.denoise_into(ao, mask, size, out)
        return out

    def denoise_into(self, ao: wp.array, mask: wp.array | None, size: int,
                     out: wp.array) -> None:
        """size×size masked box average of ``ao`` into ``out``."""
        fixed = size if mask is None and size <= self.denoise_static_size else 0
        self._launch(K.denoise_kernel(mask is not None, fixed), tuple(ao.shape),
                     [ao, self._mask(mask), int(size), out])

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
        ph = K.Phong()
        ph.ka, ph.kd, ph.ks, ph.shininess = phong.ka, phong.kd, phong.ks, phong.shininess
        ph.light = wp.vec3(*phong.light_dir)
        ph.light_colour = wp.vec3(*phong.light_color)
        ph.background = wp.vec3(*phong.background)
        ph.fx, ph.fy, ph.cx, ph.cy = camera.fx, camera.fy, camera.cx, camera.cy
        kernel = K.composite_kernel(ao is not None, phong.ks > 0.0, camera.is_perspective,
                                    mask is not None)
        self._launch(kernel, (h, w), [albedo, self._dummy_plane if ao is None else ao,
                                      normals, depth, self._mask(mask), ph, out])

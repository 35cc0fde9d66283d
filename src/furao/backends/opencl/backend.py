"""The OpenCL backend class: data movement and one launcher per SPEC stage, in the CPU or
the GPU kernel shape (see :mod:`furao.backends.opencl`)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pyopencl.tools as cl_tools

from ... import colour
from ...params import Camera, PhongComposite
from ...validation import FuraoError
from ..options import OpenCLOptions
from . import strand
from .devices import KERNEL_SHAPES, Found, default_shape, vector_width
from .programs import _literal, _source, _state, constant_defines
from .ssao import TILE_H, TILE_W, SSAOLaunchers

#: GPU shape: local size of 1-D kernels and of 2-D (image) kernels, work-items.
LOCAL_1D, LOCAL_2D = 256, (32, 8)
#: CPU shape: the work-group width of straight-line kernels, a power of two (see
#: ``OpenCLBackend._exact_launch``): a bounded set of compiled shapes however many image
#: sizes are rendered.
CPU_GROUP = 256
#: GPU shape: pixels per work-item of the vertical blur pass (rows LOCAL_2D[1] apart).
BLUR_ROWS = 4

_IN_TYPES = {"uint8": "uchar", "uint16": "ushort", "float32": "float", "float64": "double"}


def _round_up(size: int, step: int) -> int:
    return -(-size // step) * step


# -- the backend --------------------------------------------------------------------------------


class OpenCLClock:
    """The device clock of an OpenCL backend: markers on its queue, and its kernel events."""

    clock = "opencl-profiling"

    def __init__(self, backend: OpenCLBackend) -> None:
        self.queue = backend.queue
        self.context = backend.context
        self.record_events = backend.record_events
        self.synchronize = backend.synchronize
        self._begin: Any = None

    def start(self) -> None:
        self._begin = cl.enqueue_marker(self.queue)

    def stop(self) -> float:
        end = cl.enqueue_marker(self.queue)
        end.wait()
        self._begin.wait()
        return float(end.profile.end - self._begin.profile.end) * 1e-9


class OpenCLMarks:
    """:class:`furao.backends.base.StageMarks` of an OpenCL queue: markers read from their
    profiling counters."""

    clock = "opencl-profiling"

    def __init__(self, queue: cl.CommandQueue) -> None:
        self.queue = queue

    def mark(self) -> cl.Event:
        return cl.enqueue_marker(self.queue)

    def seconds(self, start: cl.Event, stop: cl.Event) -> float:
        return float(stop.profile.end - start.profile.end) * 1e-9

    @staticmethod
    def readable(queue: cl.CommandQueue) -> bool:
        """Whether ``queue``'s markers carry profiling counters (a driver may time kernels
        but not markers, CL_PROFILING_INFO_NOT_AVAILABLE)."""
        try:
            marker = cl.enqueue_marker(queue)
            marker.wait()
            return int(marker.profile.end) > 0
        except cl.Error:
            return False


class OpenCLBackend(SSAOLaunchers):
    """Every SPEC stage as OpenCL C kernels on one device, in ``precision``."""

    def __init__(self, found: Found, precision: str = "float32", *,
                 fast_math: bool = False, kernel_shape: str | None = None,
                 options: OpenCLOptions | None = None) -> None:
        options = OpenCLOptions() if options is None else options
        self.options = options
        if precision == "float64" and not found.fp64:
            raise FuraoError(
                f"{found.name} ({found.device.name.strip()}) has no cl_khr_fp64: "
                "float64 precision needs it; use float32 (--precision float32)")
        self.name = found.name
        self.precision = precision
        self.dtype = np.dtype(precision)
        self.device = found.description
        self.platform_version = found.platform_version
        """The OpenCL platform's version string (names the implementation and its release)."""
        self.fast_math = fast_math
        self._state = _state(found.device)
        self.context = self._state.context
        self.queue = self._state.queue
        dev = found.device
        self.max_alloc = int(dev.max_mem_alloc_size)
        """Largest single buffer the device allows, bytes."""
        self.local_mem = int(dev.local_mem_size)
        """Local memory of one work-group, bytes (bounds the GPU shape's tiles)."""
        self.max_constant = int(dev.max_constant_buffer_size)
        """Largest __constant buffer, bytes (bounds the GPU shape's blur taps)."""
        self.max_group = int(dev.max_work_group_size)
        """Most work-items in one work-group."""
        shape = default_shape(dev) if kernel_shape is None else kernel_shape
        if shape not in KERNEL_SHAPES:
            raise FuraoError(f"kernel_shape={shape!r} is not a kernel shape: use 'cpu' or 'gpu'")
        self._shape = shape
        double = precision == "float64"
        self.vector_width = vector_width(dev, double)
        """SIMD lanes per work-item of the SSAO kernels (1 on GPUs)."""
        self._on_host = bool(dev.type & cl.device_type.CPU)
        self.device_cores = int(dev.max_compute_units) if self._on_host else 1
        """Host threads the device keeps busy (CPU devices: its compute units), else 1."""
        base = ["-DREAL_DOUBLE"] if double else []
        if fast_math:
            base.append("-cl-fast-relaxed-math")
        self._base = tuple(base + constant_defines(double))
        self._real = self.dtype.type
        self._tables: dict[tuple[object, ...], cla.Array] = {}
        #: GPU shape: groups of 4 pixels each work-item of the uint8 L* / L*a*b* kernel
        #: converts (one group a pass, the work-items side by side; 0: one pixel a
        #: work-item, the kernel of other input types); ``OpenCLOptions.lab_groups``.
        self.lab_groups = options.lab_groups
        if options.local_mem is not None:
            self.local_mem = options.local_mem
        self._recording: list[list[cl.Event]] = []
        self._clock: OpenCLClock | None = None
        self._marks_readable: bool | None = None
        #: The allocator of every buffer this backend makes (outputs, uploads, tables): the
        #: device's pool, so that a stage's output reuses a buffer a freed array returned
        #: (a fresh buffer costs a driver allocation on the host, and NVIDIA's OpenCL maps
        #: it on first use, inside the first kernel's time); None: a new buffer every time.
        self.allocator: Any = self._state.pool

    # -- programs and kernels ----------------------------------------------------------------

    @property
    def kernel_shape(self) -> str:
        """"cpu" or "gpu": which kernels the stages launch (see :mod:`furao.backends.opencl`)."""
        return self._shape


    @property
    def ssao_tile(self) -> str:
        """GPU shape, orthographic SSAO: "auto" (the first of :data:`SSAO_TILES` that fits
        the device's local memory) or one of them (from :class:`OpenCLOptions`)."""
        return self.options.ssao_tile

    @property
    def _gpu(self) -> bool:
        return self._shape == "gpu"

    @property
    def program_builds(self) -> int:
        """How many programs have been built on this backend's device so far."""
        return self._state.builds

    def kernel(self, program: str, name: str, *defines: str) -> cl.Kernel:
        """The cached kernel ``name`` of ``program`` built with ``defines`` (``-D`` options)."""
        if self._gpu:
            defines = (*defines, "GPU_SHAPE", f"TILE_W={TILE_W}", f"TILE_H={TILE_H}",
                       f"BLUR_ROWS={BLUR_ROWS}")
        options = self._base + tuple(sorted(f"-D{d}" for d in defines))
        state = self._state
        key = (program, options, name)
        knl = state.kernels.get(key)
        if knl is not None:
            return knl
        with state.lock:
            prg = state.programs.get((program, options))
            if prg is None:
                try:
                    prg = cl.Program(self.context, _source(program)).build(options=list(options))
                except cl.Error as exc:
                    raise FuraoError(f"OpenCL program {program}.cl failed to build on "
                                     f"{self.name}: {exc}") from None
                state.programs[(program, options)] = prg
                state.builds += 1
            knl = state.kernels.setdefault(key, cl.Kernel(prg, name))
        return knl

    def device_clock(self) -> OpenCLClock | None:
        """Queue markers read from their profiling counters (see
        :class:`furao.backends.base.DeviceClock`), with this backend's kernel events
        (``record_events``); None where the queue has no profiling (host clock)."""
        if not self.queue.properties & cl.command_queue_properties.PROFILING_ENABLE:
            return None
        if self._clock is None:
            self._clock = OpenCLClock(self)
        return self._clock

    def stage_marks(self) -> OpenCLMarks | None:
        """Queue markers between the pipeline's stages (see
        :class:`furao.backends.base.StageMarks`) on a device apart from the host (a GPU)
        whose queue profiles and times its markers; None on a CPU device, where the host
        clock is the device's, and where markers carry no time (host clock then too)."""
        if self.device_clock() is None or self._on_host:
            return None
        if self._marks_readable is None:
            self._marks_readable = OpenCLMarks.readable(self.queue)
        return OpenCLMarks(self.queue) if self._marks_readable else None

    @contextmanager
    def record_events(self) -> Iterator[list[cl.Event]]:
        """Collect the event of every kernel this backend enqueues while the block runs.

        The list is filled in launch order (uploads and other copies are not kernels and are
        not recorded); with the queue's profiling on, each event's ``profile.start`` and
        ``profile.end`` time the kernel on the device (see :mod:`furao.bench.timing`).
        """
        events: list[cl.Event] = []
        self._recording.append(events)
        try:
            yield events
        finally:
            self._recording = [r for r in self._recording if r is not events]

    def _run(self, knl: cl.Kernel, size: tuple[int, ...], *args: Any,
             local: tuple[int, ...] | None = None) -> None:
        """Launch ``knl`` over ``size`` work-items.

        With ``local`` (or on the GPU shape, default 256 or 32 x 8) the global size is rounded
        up to whole work-groups, and the kernel must return for work-items past ``size``.
        Without it on the CPU shape, the launch covers ``size`` exactly and the kernel has no
        bounds test (see :meth:`_exact_launch`)."""
        if not self._gpu and local is None:
            events = self._exact_launch(knl, size, args)
        else:
            if local is None:
                local = (LOCAL_1D,) if len(size) == 1 else LOCAL_2D
            rounded = tuple(_round_up(s, g) for s, g in zip(size, local, strict=True))
            events = [knl(self.queue, rounded, local, *args)]
        for recorded in self._recording:  # empty unless record_events() is active
            recorded.extend(events)

    def _exact_launch(self, knl: cl.Kernel, size: tuple[int, ...],
                      args: tuple[Any, ...]) -> list[cl.Event]:
        """CPU shape: ``size`` exactly, in work-groups one row high and a power of two wide.

        The largest multiple of CPU_GROUP along x runs in groups of CPU_GROUP; the columns
        left (fewer than CPU_GROUP) run as strips of 128, 64, ... 1 columns (a 1-D remainder
        as single items). PoCL compiles a kernel once per work-group size, so a kernel has at
        most 9 compiled shapes whatever the image sizes, where its own choice of group (one
        per global size) compiled it again for each new size. Wide groups matter on PoCL: each
        group costs about 0.35 µs, and 64-wide ones made the blur twice as slow at Full HD.
        Only ``get_global_id`` may be read: each launch has its own global size."""
        rows = size[1:]
        zeros = (0,) * len(rows)
        events = []
        start, step = 0, CPU_GROUP
        while start < size[0]:
            left = size[0] - start
            if not rows and left < CPU_GROUP:
                step = 1  # a 1-D tail: fewer than CPU_GROUP single items
            while step > left:
                step //= 2
            count = left // step * step
            events.append(knl(self.queue, (count, *rows), (step, *(1 for _ in rows)), *args,
                              global_offset=(start, *zeros)))
            start += count
        return events

    def _fits(self, knl: cl.Kernel, local: tuple[int, ...], nbytes: int) -> bool:
        """Whether ``knl`` runs with work-groups of ``local`` and ``nbytes`` of local memory."""
        items = math.prod(local)
        most = knl.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                       self._state.device)
        return items <= min(most, self.max_group) and nbytes <= self.local_mem

    def _i(self, value: int) -> np.int32:
        return np.int32(value)

    def _r(self, value: float) -> np.floating:
        """A kernel scalar in the working precision (beyond its range: ±inf, on purpose)."""
        with np.errstate(over="ignore"):
            return self._real(value)

    # -- data movement -----------------------------------------------------------------------

    def _check_size(self, shape: tuple[int, ...], dtype: np.dtype, what: str) -> None:
        count = math.prod(shape)
        nbytes = count * np.dtype(dtype).itemsize
        if nbytes > self.max_alloc:
            raise FuraoError(
                f"{what} of shape {tuple(shape)} ({nbytes / 2**20:.1f} MiB) exceeds the largest "
                f"buffer {self.name} allows ({self.max_alloc / 2**20:.1f} MiB); "
                "use a smaller image")
        if count * 3 >= 2**31:
            raise FuraoError(f"{what} of shape {tuple(shape)} has too many elements for 32-bit "
                             "indexing in the OpenCL kernels")

    def _allocator_for(self, nbytes: int) -> Any:
        """The allocator of an ``nbytes`` buffer: :attr:`allocator`, except where a pool would
        round the buffer up past the device's largest allocation (then a buffer of its own)."""
        pool = self.allocator
        if (isinstance(pool, cl_tools.MemoryPool)
                and pool.alloc_size(pool.bin_number(max(nbytes, 1))) > self.max_alloc):
            return None
        return pool

    def free_held(self) -> None:
        """Release the buffers the device's pool holds for reuse (buffers of live arrays stay;
        the pool is shared by every backend on this device)."""
        self._state.pool.free_held()

    def _empty(self, shape: tuple[int, ...], dtype: np.dtype | None = None) -> cla.Array:
        dtype = self.dtype if dtype is None else np.dtype(dtype)
        self._check_size(shape, dtype, "an output")
        nbytes = math.prod(shape) * dtype.itemsize
        return cla.empty(self.queue, shape, dtype, allocator=self._allocator_for(nbytes))

    def to_device(self, host: np.ndarray) -> cla.Array:
        host = np.ascontiguousarray(host)
        self._check_size(host.shape, host.dtype, "an input")
        return cla.to_device(self.queue, host, allocator=self._allocator_for(host.nbytes))

    def to_numpy(self, array: cla.Array) -> np.ndarray:
        return array.get(queue=self.queue)

    def from_native(self, obj: object) -> cla.Array | None:
        if isinstance(obj, cla.Array) and obj.context == self.context and obj.flags.c_contiguous:
            return obj
        return None

    def synchronize(self) -> None:
        self.queue.finish()

    def _table(self, key: tuple[object, ...], make: object,
               dtype: np.dtype | type | None = None) -> cla.Array:
        """A small host-made table uploaded once (keyed by what it depends on), as ``dtype``
        (default: the backend's real type)."""
        table = self._tables.get(key)
        if table is None:
            host = make() if callable(make) else make
            host = np.ascontiguousarray(host, dtype=self.dtype if dtype is None else dtype)
            table = cla.to_device(self.queue, host, allocator=self._allocator_for(host.nbytes))
            if len(self._tables) > 64:
                self._tables.clear()
            self._tables[key] = table
        return table

    def _real_array(self, array: cla.Array) -> cla.Array:
        """``array`` in the working dtype (converted on the device where it is not)."""
        if array.dtype == self.dtype:
            return array
        out = self._empty(array.shape)
        knl = self.kernel("stages", "cast", f"IN_T={_IN_TYPES[array.dtype.name]}",
                          "CHANNELS=1")
        self._run(knl, (max(array.size, 1),), array.data, self._i(array.size), out.data)
        return out

    # -- stages 1-3 ----------------------------------------------------------------------------

    def lab(self, image: cla.Array, *, linear: bool,
            lstar_only: bool) -> tuple[cla.Array, cla.Array | None]:
        if image.dtype.kind == "f":
            image = self._real_array(image)
        h, w, channels = image.shape
        kind = image.dtype.name
        defines = [f"IN_T={_IN_TYPES[kind]}", f"CHANNELS={channels}"]
        if linear:
            defines.append("LINEAR")
        if lstar_only:
            defines.append("LSTAR_ONLY")
        if kind == "uint8":
            defines.append("DECODE_LUT")
            lut = self._table(("decode", linear), lambda: colour.byte_decode_table(linear))
        else:
            lut = None
            if kind == "uint16":
                defines.append(f"IN_SCALE={_literal(65535.0, self.precision == 'float64')}")
        n = h * w
        lstar = self._empty((h, w))
        if self._gpu:
            # a*b* interleaved by the kernel; uint8: 4 pixels (CHANNELS words) per work-item
            ab_out = None if lstar_only else self._empty((h, w, 2))
            name, items = "lab", n
            if kind == "uint8" and self.lab_groups > 0:
                name, items = "lab_words", -(-n // (4 * self.lab_groups))
            if name == "lab_words" and self.lab_groups == 1 and n % 4 == 0:
                defines.append("LAB_WHOLE")  # whole groups, one a work-item: no loop
            self._run(self.kernel("stages", name, *defines), (items,), image.data,
                      None if lut is None else lut.data, self._i(n), lstar.data,
                      None if ab_out is None else ab_out.data)
            return lstar, ab_out
        planes = None if lstar_only else self._empty((2, h, w))
        knl = self.kernel("stages", "lab", *defines)
        self._run(knl, (n,), image.data, None if lut is None else lut.data, self._i(n),
                  lstar.data, None if planes is None else planes.data)
        if planes is None:
            return lstar, None
        ab = self._empty((h, w, 2))
        self._run(self.kernel("stages", "interleave"), ((n + 7) // 8,), planes.data,
                  self._i(n), ab.data)
        return lstar, ab

    def height(self, lstar: cla.Array, *, invert: bool, normalize: bool) -> cla.Array:
        lstar = self._real_array(lstar)
        n = lstar.size
        out = self._empty(lstar.shape)
        self._run(self.kernel("stages", "height", *(["INVERT"] if invert else [])), (n,),
                  lstar.data, self._i(n), out.data)
        if normalize and self._gpu:
            groups = max(1, min(1024, -(-n // (LOCAL_1D * 8))))
            lo, hi = self._empty((groups,)), self._empty((groups,))
            self._run(self.kernel("stages", "minmax_groups"), (groups * LOCAL_1D,), out.data,
                      self._i(n), lo.data, hi.data)
            self._run(self.kernel("stages", "minmax_groups_final"), (LOCAL_1D,), lo.data,
                      hi.data, self._i(groups))
            self._run(self.kernel("stages", "normalize_range"), (n,), out.data, lo.data,
                      hi.data, self._i(n))
        elif normalize:
            parts = min(n, 1024)
            lo, hi = self._empty((parts,)), self._empty((parts,))
            # groups of one: the kernel strides by its global size, which must be ``parts``
            self._run(self.kernel("stages", "minmax_partial"), (parts,), out.data, self._i(n),
                      lo.data, hi.data, local=(1,))
            self._run(self.kernel("stages", "minmax_final"), (1,), lo.data, hi.data,
                      self._i(parts))
            self._run(self.kernel("stages", "normalize_range"), (n,), out.data, lo.data, hi.data,
                      self._i(n))
        return out

    def blur(self, plane: cla.Array, weights: np.ndarray, edge: str) -> cla.Array:
        plane = self._real_array(plane)
        h, w = plane.shape
        taps = self._table(("taps", weights.tobytes()), weights)
        wrap = ["EDGE_WRAP"] if edge == "wrap" else []
        rows, out = self._empty((h, w)), self._empty((h, w))
        n = self._i(weights.size)
        if self._gpu and weights.size * self.dtype.itemsize <= self.max_constant:
            self._blur_tiled(plane, taps, weights.size, wrap, rows, out)
            return out
        self._run(self.kernel("stages", "blur_pass", "STEP_X", *wrap), (w, h), plane.data,
                  taps.data, n, self._i(w), self._i(h), rows.data)
        self._run(self.kernel("stages", "blur_pass", *wrap), (w, h), rows.data, taps.data, n,
                  self._i(w), self._i(h), out.data)
        return out

    def _blur_tiled(self, plane: cla.Array, taps: cla.Array, ntaps: int, wrap: list[str],
                    rows: cla.Array, out: cla.Array) -> None:
        """GPU shape: both blur passes from local-memory tiles (each pass falls back to the
        global-memory kernel, with its bounds test, where its tile would not fit)."""
        h, w = plane.shape
        r, size = ntaps // 2, self.dtype.itemsize
        n, wi, hi = self._i(ntaps), self._i(w), self._i(h)
        across = self.kernel("stages", "blur_rows_tile", *wrap)
        line = (LOCAL_1D + 2 * r) * size
        if self._fits(across, (LOCAL_1D, 1), line):
            self._run(across, (w, h), plane.data, taps.data, n, wi, hi, cl.LocalMemory(line),
                      rows.data, local=(LOCAL_1D, 1))
        else:
            self._run(self.kernel("stages", "blur_pass", "STEP_X", *wrap), (w, h), plane.data,
                      taps.data, n, wi, hi, rows.data)
        down = self.kernel("stages", "blur_cols_tile", *wrap)
        tw, th = LOCAL_2D
        tile = tw * (th * BLUR_ROWS + 2 * r) * size
        if self._fits(down, LOCAL_2D, tile):
            self._run(down, (w, -(-h // BLUR_ROWS)), rows.data, taps.data, n, wi, hi,
                      cl.LocalMemory(tile), out.data)
        else:
            self._run(self.kernel("stages", "blur_pass", *wrap), (w, h), rows.data, taps.data,
                      n, wi, hi, out.data)

    def albedo(self, lstar_blurred: cla.Array, ab: cla.Array) -> cla.Array:
        lstar_blurred, ab = self._real_array(lstar_blurred), self._real_array(ab)
        h, w = lstar_blurred.shape
        out = self._empty((h, w, 3))
        self._run(self.kernel("stages", "albedo"), (h * w,), lstar_blurred.data, ab.data,
                  self._i(h * w), out.data)
        return out

    # -- stage 4 -------------------------------------------------------------------------------

    def texture_surface(self, height: cla.Array, *, height_scale: float, z0: float,
                        edge: str) -> tuple[cla.Array, cla.Array]:
        height = self._real_array(height)
        h, w = height.shape
        depth, normals = self._empty((h, w)), self._empty((h, w, 3))
        knl = self.kernel("stages", "texture_surface", *(["EDGE_WRAP"] if edge == "wrap" else []))
        self._run(knl, (w, h), height.data, self._i(w), self._i(h), self._r(height_scale),
                  self._r(z0 - height_scale), depth.data, normals.data)
        return depth, normals

    def sample_uv(self, texture: cla.Array, uv: cla.Array, mask: cla.Array | None, *,
                  uv_scale: float) -> cla.Array:
        texture, uv = self._real_array(texture), self._real_array(uv)
        ht, wt, channels = texture.shape
        h, w = uv.shape[:2]
        out = self._empty((h, w, channels))
        defines = [f"TEX_CHANNELS={channels}"] + (["HAS_MASK"] if mask is not None else [])
        self._run(self.kernel("stages", "sample_uv", *defines), (h * w,), texture.data,
                  self._i(wt), self._i(ht), uv.data, None if mask is None else mask.data,
                  self._i(h * w), self._r(uv_scale), out.data)
        return out

    def displace(self, depth: cla.Array, normals: cla.Array, height: cla.Array,
                 mask: cla.Array | None, *, height_scale: float) -> cla.Array:
        depth, normals = self._real_array(depth), self._real_array(normals)
        height = self._real_array(height)
        n = depth.size
        out = self._empty(depth.shape)
        knl = self.kernel("stages", "displace", *(["HAS_MASK"] if mask is not None else []))
        self._run(knl, (n,), depth.data, normals.data, height.data,
                  None if mask is None else mask.data, self._i(n), self._r(height_scale),
                  out.data)
        return out

    # -- stage 6 -------------------------------------------------------------------------------

    def composite(self, albedo: cla.Array, ao: cla.Array | None, normals: cla.Array,
                  depth: cla.Array, mask: cla.Array | None, camera: Camera,
                  phong: PhongComposite) -> cla.Array:
        albedo, normals, depth = (self._real_array(a) for a in (albedo, normals, depth))
        h, w = depth.shape
        specular = phong.ks > 0.0
        defines, ao, prm = self.composite_setup(ao, mask, camera, phong, specular=specular,
                                                eye=specular)
        out = self._empty((h, w, 3))
        self._run(self.kernel("stages", "composite", *defines), (w, h), albedo.data,
                  None if ao is None else ao.data, normals.data, depth.data,
                  None if mask is None else mask.data, prm.data, self._i(w), self._i(h),
                  out.data)
        return out

    def composite_setup(self, ao: cla.Array | None, mask: cla.Array | None, camera: Camera,
                        phong: PhongComposite, *, specular: bool,
                        eye: bool) -> tuple[list[str], cla.Array | None, cla.Array]:
        """What a composite kernel (Phong or strand) is built and called with: its defines
        (HAS_AO; SPECULAR when ``specular``; PERSPECTIVE when the kernel needs the vector
        toward the eye, ``eye``, under a perspective camera; HAS_MASK), the AO as this
        precision's array, and the parameter table of common.cl's stage-6 section."""
        defines = []
        if ao is not None:
            defines.append("HAS_AO")
            ao = self._real_array(ao)
        if specular:
            defines.append("SPECULAR")
        if eye and camera.is_perspective:
            defines.append("PERSPECTIVE")
        if mask is not None:
            defines.append("HAS_MASK")
        values = (phong.ka, phong.kd, phong.ks, phong.shininess, *phong.light_dir,
                  *phong.light_color, *phong.background, camera.fx, camera.fy, camera.cx,
                  camera.cy)
        return defines, ao, self._table(("phong", values), np.asarray(values, dtype=np.float64))

    # -- fur direction and strand shading (kernels in kernels/strand.cl) -----------------------

    def structure_products(self, plane: cla.Array,
                           edge: str) -> tuple[cla.Array, cla.Array, cla.Array]:
        return strand.structure_products(self, plane, edge)

    def orientation(self, jxx: cla.Array, jxy: cla.Array, jyy: cla.Array) -> cla.Array:
        return strand.orientation(self, jxx, jxy, jyy)

    def strand_composite(self, albedo: cla.Array, ao: cla.Array | None, normals: cla.Array,
                         depth: cla.Array, mask: cla.Array | None, camera: Camera,
                         phong: PhongComposite, direction: cla.Array) -> cla.Array:
        return strand.strand_composite(self, albedo, ao, normals, depth, mask, camera,
                                       phong, direction)

"""The OpenCL backend: every SPEC stage as OpenCL C kernels (``opencl/*.cl``), via PyOpenCL.

Devices are named ``"opencl:pocl"`` (PoCL's multi-threaded CPU device) and
``"opencl:<slug>"`` (a short lowercase slug of any other device's name, e.g.
``"opencl:nvidia-h100-80gb-hbm3"``); :func:`create` also accepts any case-insensitive
substring of a device or platform name (``"opencl:nvidia"``), and plain ``"opencl"``, which
honours ``PYOPENCL_CTX`` when it is set and otherwise takes the fastest usable device.

Programs are built once per (device, option set) and cached with their ``cl.Kernel`` objects;
options that switch work off are compile-time ``#define``\\ s, colour constants come from
:mod:`furao.colour` as ``-D`` options, and ``-cl-fast-relaxed-math`` is used only when asked
for (``fast_math=True`` or ``FURAO_OPENCL_FAST_MATH=1``). Device arrays are
``pyopencl.array.Array``; data stays on the device between stages.

Kernel shapes: every stage has two. The CPU shape (PoCL and other CPU devices) launches exact
global sizes with no local size, so kernels need no bounds test and PoCL vectorises them across
work-items; SSAO shades several adjacent pixels per work-item with explicit vector types. The
GPU shape (``-DGPU_SHAPE``) launches explicit local sizes (256, or 32 x 8 for images) with
global sizes rounded up and a bounds test, reads uint8 images as whole 32-bit words (4 pixels
per work-item), writes a*b* interleaved directly, and runs the blur, the denoise and
orthographic SSAO from tiles in local memory (falling back to the global-memory kernels where
a tile would not fit). The shape follows the device type (GPU devices: "gpu", others: "cpu");
``kernel_shape="cpu" | "gpu"`` (:func:`create`, :class:`OpenCLBackend`) or the environment
variable ``FURAO_OPENCL_SHAPE=cpu|gpu`` forces one, e.g. to test the GPU shape on PoCL.
"""

from __future__ import annotations

import math
import os
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pyopencl.tools as cl_tools

from .. import colour
from ..params import Camera, PhongComposite, SSAOParams
from ..sampling import SampleSet
from ..validation import FuraoError
from . import DeviceInfo

#: How to get an OpenCL platform (PoCL, a CPU implementation, comes with the extra).
INSTALL_HINT = "pip install 'furao[opencl]'"
#: Set to 1 to build every program with -cl-fast-relaxed-math.
FAST_MATH_ENV = "FURAO_OPENCL_FAST_MATH"
#: Registry ranks ("fastest available" order): GPUs, then PoCL's CPU device, then the rest.
RANK_GPU, RANK_POCL, RANK_OTHER = 10, 20, 30
#: Widest SIMD the vectorised kernels use on CPU devices (lanes of one work-item).
MAX_VECTOR_WIDTH = 16
#: Set to "cpu" or "gpu" to force a kernel shape (default: from the device type).
SHAPE_ENV = "FURAO_OPENCL_SHAPE"
#: The kernel shapes (see the module docstring).
KERNEL_SHAPES = ("cpu", "gpu")
#: Set to a whole number: groups of 4 pixels each work-item of the GPU shape's uint8
#: L* / L*a*b* kernel converts (default 1; 0: the one-pixel-a-work-item kernel other inputs
#: take; a tuning knob for benchmarks).
LAB_GROUPS_ENV = "FURAO_OPENCL_LAB_GROUPS"
#: GPU shape: local size of 1-D kernels and of 2-D (image) kernels, work-items.
LOCAL_1D, LOCAL_2D = 256, (32, 8)
#: GPU shape: pixel block (and local size) of the tiled SSAO and denoise kernels; 256
#: work-items, which NVIDIA's OpenCL allows for them (it reports 256 as their largest
#: work-group, so a 32 × 16 block would leave them unused).
TILE_W, TILE_H = 32, 8
#: GPU shape: pixels per work-item of the vertical blur pass (rows LOCAL_2D[1] apart).
BLUR_ROWS = 4
#: GPU shape, orthographic SSAO: the kernels ``ssao_tile`` may name, in the order "auto"
#: tries them (each where its local memory fits): the quad-term tile with two pixel rows a
#: work-item ("quad2"), with one ("quad"), the texel tile ("texel"), the global kernel.
SSAO_TILES = ("quad2", "quad", "texel", "global")

_PROBE_SOURCE = """
__kernel void probe(__global float *a) { a[get_global_id(0)] = cbrt(a[0]) + 1.0f; }
"""
_IN_TYPES = {"uint8": "uchar", "uint16": "ushort", "float32": "float", "float64": "double"}


# -- device discovery ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Found:
    """One OpenCL device as discovered: its registry name and whether it can build kernels."""

    name: str
    device: cl.Device
    platform_name: str
    platform_version: str
    usable: bool
    reason: str
    rank: int
    fp64: bool

    @property
    def description(self) -> str:
        d = self.device
        kind = cl.device_type.to_string(d.type).lower()
        return (f"{d.name.strip()} ({kind}, {d.max_compute_units} compute units) on "
                f"{self.platform_name.strip()}, {d.version.strip()}")


_scan_lock = threading.Lock()
_scan: list[_Found] | None = None
_scan_error: str = ""


def _slug(text: str) -> str:
    """Short lowercase slug of a device name: runs of other characters become one '-'."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "device"


def _is_pocl_cpu(device: cl.Device, platform_name: str) -> bool:
    pocl = "portable computing language" in platform_name.lower() or "pocl" in platform_name.lower()
    return pocl and bool(device.type & cl.device_type.CPU)


def _probe(device: cl.Device) -> str:
    """Build a one-line kernel on ``device``: '' if it works, else the reason it does not."""
    try:
        state = _state(device)
        cl.Program(state.context, _PROBE_SOURCE).build()
    except Exception as exc:  # noqa: BLE001 - a broken driver must not hide the other devices
        lines = [ln.strip() for ln in str(exc).splitlines() if "error" in ln.lower()]
        detail = next((ln for ln in lines if not ln.startswith("clBuildProgram")), "")
        return f"the device cannot build OpenCL programs ({detail or type(exc).__name__})"
    return ""


def _discover() -> tuple[list[_Found], str]:
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:
        return [], f"no OpenCL platform found ({exc}); {INSTALL_HINT} installs PoCL (a CPU OpenCL)"
    if not platforms:
        return [], f"no OpenCL platform found; {INSTALL_HINT} installs PoCL (a CPU OpenCL)"
    raw: list[tuple[cl.Device, str, str]] = []
    for platform in platforms:
        try:
            raw.extend((d, platform.name, platform.version) for d in platform.get_devices())
        except cl.Error:
            continue  # a platform with no devices
    if not raw:
        return [], f"no OpenCL device found; {INSTALL_HINT} installs PoCL (a CPU OpenCL)"
    found: list[_Found] = []
    taken: set[str] = set()
    for device, platform_name, platform_version in raw:
        reason = _probe(device)
        pocl = _is_pocl_cpu(device, platform_name)
        base = "pocl" if pocl and not reason and "pocl" not in taken else _slug(device.name)
        name, k = base, 2
        while name in taken:
            name, k = f"{base}-{k}", k + 1
        taken.add(name)
        gpu = bool(device.type & cl.device_type.GPU)
        rank = RANK_GPU if gpu else RANK_POCL if pocl else RANK_OTHER
        found.append(_Found(name=f"opencl:{name}", device=device, platform_name=platform_name,
                            platform_version=platform_version.strip(), usable=not reason,
                            reason=reason, rank=rank, fp64="cl_khr_fp64" in device.extensions))
    return found, ""


def _devices_found() -> tuple[list[_Found], str]:
    global _scan, _scan_error
    with _scan_lock:
        if _scan is None:
            _scan, _scan_error = _discover()
        return _scan, _scan_error


def refresh() -> None:
    """Forget the discovered devices (and their contexts), so the next call scans again."""
    global _scan, _scan_error
    with _scan_lock:
        _scan, _scan_error = None, ""
    with _states_lock:
        _states.clear()


def devices() -> list[DeviceInfo]:
    """One entry per OpenCL device found, or one unavailable entry saying why there is none."""
    found, error = _devices_found()
    if error:
        return [DeviceInfo(name="opencl", available=False, reason=error)]
    return [DeviceInfo(name=f.name, available=f.usable, reason=f.reason,
                       description=f.description, rank=f.rank,
                       precisions=("float32", "float64") if f.fp64 else ("float32",))
            for f in found]


def _select(name: str) -> _Found:
    """The device that ``name`` ("opencl", "opencl:<name or substring>") stands for."""
    found, error = _devices_found()
    if error:
        raise FuraoError(f"backend {name!r} is unavailable: {error}")
    usable = sorted((f for f in found if f.usable), key=lambda f: f.rank)
    query = name.split(":", 1)[1].strip().lower() if ":" in name else ""
    if not query:
        if os.environ.get("PYOPENCL_CTX"):
            return _from_pyopencl_ctx(found)
        if not usable:
            raise FuraoError("no usable OpenCL device: " + "; ".join(
                f"{f.name}: {f.reason}" for f in found))
        return usable[0]
    exact = [f for f in found if f.name == f"opencl:{query}"]
    matches = exact or [f for f in found if query in f.name.lower()
                        or query in f.device.name.lower() or query in f.platform_name.lower()
                        or (query == "pocl" and _is_pocl_cpu(f.device, f.platform_name))]
    if not matches:
        names = ", ".join(f.name for f in found)
        raise FuraoError(f"no OpenCL device matches {name!r}; found: {names}")
    ok = sorted((f for f in matches if f.usable), key=lambda f: f.rank)
    if not ok:
        raise FuraoError(f"backend {name!r} is unavailable: {matches[0].reason}")
    return ok[0]


def _from_pyopencl_ctx(found: list[_Found]) -> _Found:
    value = os.environ.get("PYOPENCL_CTX", "")
    try:
        device = cl.create_some_context(interactive=False).devices[0]
    except Exception as exc:  # noqa: BLE001 - pyopencl raises several kinds here
        raise FuraoError(f"PYOPENCL_CTX={value!r} selects no OpenCL device: {exc}") from None
    for f in found:
        if f.device.int_ptr == device.int_ptr or (
                f.device.name == device.name and f.platform_name == device.platform.name):
            if not f.usable:
                raise FuraoError(f"PYOPENCL_CTX={value!r} selects {f.name}: {f.reason}")
            return f
    raise FuraoError(f"PYOPENCL_CTX={value!r} selects {device.name!r}, which is not listed")


def create(name: str, precision: str, *, fast_math: bool | None = None,
           kernel_shape: str | None = None) -> OpenCLBackend:
    """The OpenCL backend on the device ``name`` names, at ``precision``.

    ``fast_math`` (default: the ``FURAO_OPENCL_FAST_MATH`` environment variable) builds with
    ``-cl-fast-relaxed-math``; results may then leave SPEC's tolerances. ``kernel_shape``
    ("cpu" or "gpu"; default: ``FURAO_OPENCL_SHAPE``, else from the device type) picks the
    kernels' shape (see the module docstring).
    """
    if fast_math is None:
        fast_math = os.environ.get(FAST_MATH_ENV, "").strip() in ("1", "true", "yes", "on")
    return OpenCLBackend(_select(name), precision, fast_math=fast_math,
                         kernel_shape=kernel_shape)


def default_shape(device: cl.Device) -> str:
    """The kernel shape for ``device``: ``FURAO_OPENCL_SHAPE`` if set, else "gpu" on GPUs."""
    forced = os.environ.get(SHAPE_ENV, "").strip().lower()
    if forced:
        if forced not in KERNEL_SHAPES:
            raise FuraoError(f"{SHAPE_ENV}={forced!r} is not a kernel shape: use 'cpu' or 'gpu'")
        return forced
    return "gpu" if device.type & cl.device_type.GPU else "cpu"


def _round_up(size: int, step: int) -> int:
    return -(-size // step) * step


# -- per-device state: context, queue, program and kernel caches -------------------------------


@dataclass
class _DeviceState:
    device: cl.Device
    context: cl.Context
    queue: cl.CommandQueue
    pool: Any = None
    """The device's buffer pool (``pyopencl.tools.MemoryPool``): buffers freed by the arrays
    of every backend on this device are kept and handed out again."""
    programs: dict[tuple[str, tuple[str, ...]], cl.Program] = field(default_factory=dict)
    kernels: dict[tuple[str, tuple[str, ...], str], cl.Kernel] = field(default_factory=dict)
    builds: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


_states_lock = threading.Lock()
_states: dict[int, _DeviceState] = {}
_sources: dict[str, str] = {}


def _state(device: cl.Device) -> _DeviceState:
    with _states_lock:
        state = _states.get(device.int_ptr)
        if state is None:
            context = cl.Context([device])
            # profiling on, so that device events can time the stages (furao.bench)
            queue = cl.CommandQueue(
                context, properties=cl.command_queue_properties.PROFILING_ENABLE)
            pool = cl_tools.MemoryPool(cl_tools.ImmediateAllocator(queue))
            state = _DeviceState(device, context, queue, pool)
            _states[device.int_ptr] = state
        return state


def _source(program: str) -> str:
    """common.cl followed by ``<program>.cl``, read from the package once."""
    if program not in _sources:
        folder = resources.files("furao.backends") / "opencl"
        common = (folder / "common.cl").read_text(encoding="utf-8")
        _sources[program] = common + "\n" + (folder / f"{program}.cl").read_text(encoding="utf-8")
    return _sources[program]


def _literal(value: float, double: bool) -> str:
    text = repr(float(value))
    return f"({text})" if double else f"({text}f)"


def colour_defines(double: bool) -> list[str]:
    """The -D options carrying :mod:`furao.colour`'s constants (C_* names in common.cl)."""
    values: dict[str, float] = {
        "SRGB_DECODE_BREAK": colour.SRGB_DECODE_BREAK,
        "SRGB_ENCODE_BREAK": colour.SRGB_ENCODE_BREAK,
        "SRGB_LINEAR_SLOPE": colour.SRGB_LINEAR_SLOPE,
        "SRGB_GAMMA": colour.SRGB_GAMMA,
        "SRGB_A": colour.SRGB_A,
        "LAB_DELTA": colour.LAB_DELTA,
        "LAB_EPSILON": colour.LAB_EPSILON,
        "LAB_SLOPE": colour.LAB_SLOPE,
        "LAB_OFFSET": colour.LAB_OFFSET,
    }
    for axis, white in zip("XYZ", colour.WHITE_XYZ, strict=True):
        values[f"WHITE_{axis}"] = white
    for r in range(3):
        for c in range(3):
            values[f"RGB2XYZ_{r}{c}"] = colour.RGB_TO_XYZ[r, c]
            values[f"XYZ2RGB_{r}{c}"] = colour.XYZ_TO_RGB[r, c]
    return [f"-DC_{key}={_literal(v, double)}" for key, v in values.items()]


def _vector_width(device: cl.Device, double: bool) -> int:
    """SIMD lanes per work-item for the SSAO kernels: the CPU's preferred width, 1 on GPUs."""
    if not device.type & cl.device_type.CPU:
        return 1
    preferred = (device.preferred_vector_width_double if double
                 else device.preferred_vector_width_float)
    width = 1
    while width * 2 <= min(max(int(preferred), 1), MAX_VECTOR_WIDTH):
        width *= 2
    return width


# -- the backend --------------------------------------------------------------------------------


def _lab_groups_from_env() -> int:
    text = os.environ.get(LAB_GROUPS_ENV, "").strip()
    if not text:
        return 1
    if not text.isdecimal() or not text.isascii():
        raise FuraoError(f"{LAB_GROUPS_ENV}={text!r} must be a whole number (0, 1, 2, ...)")
    return int(text)


class OpenCLBackend:
    """Every SPEC stage as OpenCL C kernels on one device, in ``precision``."""

    def __init__(self, found: _Found, precision: str = "float32", *,
                 fast_math: bool = False, kernel_shape: str | None = None) -> None:
        if precision == "float64" and not found.fp64:
            raise FuraoError(
                f"{found.name} ({found.device.name.strip()}) has no cl_khr_fp64: "
                "precision='float64' needs it; use precision='float32'")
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
        self.kernel_shape = default_shape(dev) if kernel_shape is None else kernel_shape
        double = precision == "float64"
        self.vector_width = _vector_width(dev, double)
        """SIMD lanes per work-item of the SSAO kernels (1 on GPUs)."""
        self.device_cores = int(dev.max_compute_units) if dev.type & cl.device_type.CPU else 1
        """Host threads the device keeps busy (CPU devices: its compute units), else 1."""
        base = ["-DREAL_DOUBLE"] if double else []
        if fast_math:
            base.append("-cl-fast-relaxed-math")
        self._base = tuple(base + colour_defines(double))
        self._real = self.dtype.type
        self._tables: dict[tuple[object, ...], cla.Array] = {}
        #: GPU shape: groups of 4 pixels each work-item of the uint8 L* / L*a*b* kernel
        #: converts (one group a pass, the work-items side by side; 0: one pixel a
        #: work-item, the kernel of other input types); from ``FURAO_OPENCL_LAB_GROUPS``,
        #: default 1.
        self.lab_groups = _lab_groups_from_env()
        self.ssao_tile = "auto"
        self._recording: list[list[cl.Event]] = []
        #: The allocator of every buffer this backend makes (outputs, uploads, tables): the
        #: device's pool, so that a stage's output reuses a buffer a freed array returned
        #: (a fresh buffer costs a driver allocation on the host, and NVIDIA's OpenCL maps
        #: it on first use, inside the first kernel's time); None: a new buffer every time.
        self.allocator: Any = self._state.pool

    # -- programs and kernels ----------------------------------------------------------------

    @property
    def kernel_shape(self) -> str:
        """"cpu" or "gpu": which kernels the stages launch (settable; see the module doc)."""
        return self._shape

    @kernel_shape.setter
    def kernel_shape(self, shape: str) -> None:
        if shape not in KERNEL_SHAPES:
            raise FuraoError(f"kernel_shape={shape!r} is not a kernel shape: use 'cpu' or 'gpu'")
        self._shape = shape

    @property
    def ssao_tile(self) -> str:
        """GPU shape, orthographic SSAO: "auto" (the first of :data:`SSAO_TILES` that fits
        the device's local memory) or one of them (settable, for benchmarks and tests; a
        tile that does not fit falls back to the global kernel)."""
        return self._ssao_tile

    @ssao_tile.setter
    def ssao_tile(self, tile: str) -> None:
        if tile != "auto" and tile not in SSAO_TILES:
            raise FuraoError(f"ssao_tile={tile!r} is not an SSAO tile: use 'auto' or one of "
                             f"{', '.join(SSAO_TILES)}")
        self._ssao_tile = tile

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

    def _run(self, knl: cl.Kernel, size: tuple[int, ...], *args: object,
             local: tuple[int, ...] | None = None) -> None:
        """Launch ``knl`` over ``size`` work-items: exactly (CPU shape), or rounded up to
        whole work-groups of ``local`` (GPU shape; default 256 or 32 x 8)."""
        if not self._gpu:
            event = knl(self.queue, size, None, *args)
        else:
            if local is None:
                local = (LOCAL_1D,) if len(size) == 1 else LOCAL_2D
            rounded = tuple(_round_up(s, g) for s, g in zip(size, local, strict=True))
            event = knl(self.queue, rounded, local, *args)
        for events in self._recording:  # empty unless record_events() is active
            events.append(event)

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

    def _table(self, key: tuple[object, ...], make: object) -> cla.Array:
        """A small host-made table uploaded once (keyed by what it depends on)."""
        table = self._tables.get(key)
        if table is None:
            host = make() if callable(make) else make
            host = np.ascontiguousarray(host, dtype=self.dtype)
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
            lut = self._table(("decode", linear), lambda: self._decode_table(linear))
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
            elif kind == "uint8" and n * channels % 4 == 0:
                name = "lab_word1"  # one pixel a work-item, its bytes from whole words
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

    @staticmethod
    def _decode_table(linear: bool) -> np.ndarray:
        """uint8 code → linear value, in float64 (SPEC stage 1)."""
        c = np.arange(256, dtype=np.float64) / 255.0
        return c if linear else colour.srgb_decode(c)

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
            self._run(self.kernel("stages", "minmax_partial"), (parts,), out.data, self._i(n),
                      lo.data, hi.data)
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

    # -- stage 5 -------------------------------------------------------------------------------

    def ssao(self, depth: cla.Array, normals: cla.Array, mask: cla.Array | None,
             camera: Camera, params: SSAOParams, samples: SampleSet, edge: str) -> cla.Array:
        depth, normals = self._real_array(depth), self._real_array(normals)
        if params.method == "horizon":  # horizon AO: its own kernel, in opencl_horizon.py
            from .opencl_horizon import ssao_horizon

            return ssao_horizon(self, depth, normals, mask, camera, params, samples, edge)
        h, w = depth.shape
        vw = 1 if self._gpu else self.vector_width
        defines = [f"VW={vw}"]
        if samples.method == "sao":
            defines.append("METHOD_SAO")
            if params.power != 1.0:
                defines.append("HAS_POWER")
        if camera.is_perspective:
            defines.append("PERSPECTIVE")
        if mask is not None:
            defines.append("HAS_MASK")
        if edge == "wrap":
            defines.append("EDGE_WRAP")
        key = (samples.method, samples.offsets.tobytes(), samples.rotation.tobytes())
        offsets = self._table(("offsets", *key), samples.offsets)
        rotation = self._table(("rotation", *key), samples.rotation)
        if self._gpu and not camera.is_perspective:
            tiled = self._ssao_tiled(depth, normals, mask, camera, params, samples, defines)
            if tiled is not None:
                return tiled
        reach = self._reach(camera, params, samples, w, h)
        padded = self._empty((h + 3, w + 3))
        self._run(self.kernel("ssao", "pad", *defines), (w + 3, h + 3), depth.data, self._i(w),
                  self._i(h), padded.data)
        out = self._empty((h, w))
        r = self._r
        self._run(self.kernel("ssao", "ssao", *defines), ((w + vw - 1) // vw, h), depth.data,
                  padded.data, normals.data, None if mask is None else mask.data, offsets.data,
                  rotation.data, self._i(w), self._i(h), self._i(samples.count),
                  r(params.radius), r(params.bias), r(params.intensity), r(params.power),
                  r(1.0 / params.radius), r(params.bias / params.radius),
                  r(camera.fx), r(camera.fy), r(camera.cx), r(camera.cy), r(camera.near),
                  r(camera.pixel_size), self._i(reach), out.data)
        return out

    def _ssao_tiled(self, depth: cla.Array, normals: cla.Array, mask: cla.Array | None,
                    camera: Camera, params: SSAOParams, samples: SampleSet,
                    defines: list[str]) -> cla.Array | None:
        """GPU shape, orthographic camera: A from the tiled kernel, or None where its depth
        tile (the block plus the taps' reach) and sample table do not fit in local memory."""
        h, w = depth.shape
        reach = self._tap_reach(camera, params, samples)
        if reach > 4 * (w + h + TILE_W + TILE_H):  # taps far outside the image: no tile
            return None
        apron = int(reach)
        size = self.dtype.itemsize
        table = samples.count * 4 * size
        wanted = SSAO_TILES if self._ssao_tile == "auto" else (self._ssao_tile,)
        for kind in wanted:
            if kind == "global":
                return None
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
                break
        else:
            return None
        key = (samples.method, samples.offsets.tobytes(), samples.rotation.tobytes())
        rotation = self._table(("rotation", *key), samples.rotation)
        offsets = self._table(("offsets4", *key), lambda: self._offsets4(samples))
        out = self._empty((h, w))
        r = self._r
        self._run(knl, (w, -(-h // rows)), depth.data, normals.data,
                  None if mask is None else mask.data,
                  offsets.data, rotation.data, self._i(w), self._i(h), self._i(samples.count),
                  r(params.radius), r(params.bias), r(params.intensity), r(params.power),
                  r(1.0 / params.radius), r(params.bias / params.radius), r(camera.pixel_size),
                  self._i(apron), cl.LocalMemory(tile), cl.LocalMemory(table), out.data,
                  local=(TILE_W, TILE_H))
        return out

    @staticmethod
    def _offsets4(samples: SampleSet) -> np.ndarray:
        """The GPU shape's (N, 4) sample table: hemisphere kx, ky, kz, 0; SAO ax, ay,
        ax² + ay², 0 (float64, cast on upload)."""
        table = np.zeros((samples.count, 4), dtype=np.float64)
        table[:, :3] = samples.offsets
        if samples.method == "sao":
            table[:, 2] = np.sum(samples.offsets[:, :2] ** 2, axis=1)
        return table

    @staticmethod
    def _tap_reach(camera: Camera, params: SSAOParams, samples: SampleSet) -> float:
        """Pixels that bound how far any tap lands from its pixel (orthographic cameras), with
        a margin of 2 for the bilinear footprint, rounded up."""
        if samples.method == "sao":
            longest = float(np.max(samples.offsets[:, 2]))  # α ≤ 1
        else:
            longest = float(np.max(np.linalg.norm(samples.offsets, axis=1)))
        reach = params.radius * longest / camera.pixel_size * (1.0 + 1e-6)
        return float(math.ceil(reach) + 2) if math.isfinite(reach) else math.inf

    @classmethod
    def _reach(cls, camera: Camera, params: SSAOParams, samples: SampleSet, w: int,
               h: int) -> int:
        """Pixels that bound how far any tap lands from its pixel (orthographic cameras), with
        a margin for the bilinear footprint; w + h (never interior) for perspective."""
        if camera.is_perspective:
            return w + h
        return int(min(cls._tap_reach(camera, params, samples), w + h))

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

    # -- stage 6 -------------------------------------------------------------------------------

    def composite(self, albedo: cla.Array, ao: cla.Array | None, normals: cla.Array,
                  depth: cla.Array, mask: cla.Array | None, camera: Camera,
                  phong: PhongComposite) -> cla.Array:
        albedo, normals, depth = (self._real_array(a) for a in (albedo, normals, depth))
        h, w = depth.shape
        defines = []
        if ao is not None:
            defines.append("HAS_AO")
            ao = self._real_array(ao)
        if phong.ks > 0.0:
            defines.append("SPECULAR")
            if camera.is_perspective:
                defines.append("PERSPECTIVE")
        if mask is not None:
            defines.append("HAS_MASK")
        values = (phong.ka, phong.kd, phong.ks, phong.shininess, *phong.light_dir,
                  *phong.light_color, *phong.background, camera.fx, camera.fy, camera.cx,
                  camera.cy)
        prm = self._table(("phong", values), np.asarray(values, dtype=np.float64))
        out = self._empty((h, w, 3))
        self._run(self.kernel("stages", "composite", *defines), (w, h), albedo.data,
                  None if ao is None else ao.data, normals.data, depth.data,
                  None if mask is None else mask.data, prm.data, self._i(w), self._i(h),
                  out.data)
        return out

"""Resource limits: the pixel limit every reader and renderer obeys, and the memory guard.

Before :func:`furao.render` computes anything it estimates the peak memory of its plan on the
chosen backend (host and device) and refuses, with what is needed, what is available and
which option lowers it, when that will not fit. The estimate is conservative: NumPy's peak
was measured with ``tracemalloc`` at 256² and 512² (≤ 183 B/px for the full float32 plan; the
model gives 190), device backends hold one buffer per intermediate.

Limits can be lowered (or, for the pixel count, raised) per call, or for a whole process with
the environment variables ``FURAO_MAX_PIXELS`` and ``FURAO_MEMORY_LIMIT`` (bytes; the latter
caps the memory this guard believes is available, e.g. to test it or to share a machine).
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .validation import FuraoError

#: Default largest image, in pixels (8192 × 8192). Readers check the header against it
#: before decoding, so a decompression bomb costs nothing.
DEFAULT_MAX_PIXELS = 8192 * 8192
MAX_PIXELS_ENV = "FURAO_MAX_PIXELS"
MEMORY_LIMIT_ENV = "FURAO_MEMORY_LIMIT"

#: Planes (in working floats) each intermediate holds per pixel.
PLANES: dict[str, int] = {
    "lstar": 1, "ab": 2, "height": 1, "lstar_blurred": 2, "albedo": 3, "depth": 1,
    "normals": 3, "ao": 2, "composite": 3, "illumination": 2, "lstar_deshaded": 1,
    "direction": 3,
}
#: NumPy keeps temporaries of about the size of its buffers, plus the colour conversion's.
NUMPY_FACTOR, NUMPY_EXTRA_BYTES = 2.0, 48
#: Device allocators round and pool buffers.
DEVICE_FACTOR = 1.25
#: What a render adds beyond its buffers (kernel builds, small tables), bytes.
BASE_BYTES = 32 * 2**20


def max_pixels(value: int | None = None) -> int:
    """The pixel limit: ``value`` if given, else ``FURAO_MAX_PIXELS``, else the default."""
    if value is None:
        env = os.environ.get(MAX_PIXELS_ENV)
        if not env:
            return DEFAULT_MAX_PIXELS
        try:
            value = int(env)
        except ValueError:
            raise FuraoError(f"{MAX_PIXELS_ENV} = {env!r} is not an integer") from None
        if value < 1:
            raise FuraoError(f"{MAX_PIXELS_ENV} = {env!r} is out of range: must be an "
                             "integer >= 1")
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise FuraoError(f"max_pixels = {value!r} is out of range: must be an integer >= 1")
    return value


def limit_pixels(value: int | None) -> None:
    """Set this process's pixel limit (``FURAO_MAX_PIXELS``, for every reader, worker and
    render it starts) to ``value``, checked; None leaves it as it is."""
    if value is not None:
        os.environ[MAX_PIXELS_ENV] = str(max_pixels(value))


def check_pixels(what: str, height: int, width: int, limit: int | None = None) -> None:
    """Raise if a ``height`` × ``width`` image is above the pixel limit."""
    top = max_pixels(limit)
    if height * width > top:
        raise FuraoError(f"{what} is {width}×{height} = {height * width:,} pixels, above the "
                         f"limit of {top:,} (raise it with max_pixels / --max-pixels if the "
                         "machine has the memory)")


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_available() -> int | None:
    base = Path("/sys/fs/cgroup")
    try:
        limit = (base / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return int(limit) - int((base / "memory.current").read_text())
    except (OSError, ValueError):
        return None


def _rlimit_available() -> int | None:
    """Address space left under RLIMIT_AS / RLIMIT_DATA (a ``ulimit -v`` cap)."""
    room: list[int] = []
    for which in (resource.RLIMIT_AS, getattr(resource, "RLIMIT_DATA", None)):
        if which is None:
            continue
        soft, _ = resource.getrlimit(which)
        if soft == resource.RLIM_INFINITY:
            continue
        used = 0
        try:
            for line in Path("/proc/self/status").read_text().splitlines():
                if line.startswith("VmSize:" if which == resource.RLIMIT_AS else "VmData:"):
                    used = int(line.split()[1]) * 1024
        except OSError:
            pass
        room.append(soft - used)
    return min(room) if room else None


#: Seconds a reading of the machine's free memory (/proc/meminfo, the cgroup) is reused: a
#: real-time caller renders a frame every few milliseconds, and reading both files costs
#: about 0.1 ms, a third of a GPU frame.
SYSTEM_MEMORY_TTL = 0.25
_system_reading: tuple[float, tuple[int | None, int | None]] = (-1e9, (None, None))


def _system_available() -> tuple[int | None, int | None]:
    """(MemAvailable, the cgroup's room), re-read at most every :data:`SYSTEM_MEMORY_TTL` s."""
    global _system_reading
    now = time.monotonic()
    when, values = _system_reading
    if now - when > SYSTEM_MEMORY_TTL:
        values = (_meminfo_available(), _cgroup_available())
        _system_reading = (now, values)
    return values


def host_available() -> int | None:
    """Bytes of host memory this process can still use (the smallest of every limit), or None."""
    env = os.environ.get(MEMORY_LIMIT_ENV)
    found = [v for v in (*_system_available(), _rlimit_available()) if v is not None]
    if env:
        try:
            found.append(int(float(env)))
        except ValueError:
            raise FuraoError(f"{MEMORY_LIMIT_ENV} = {env!r} is not a number of bytes") from None
    return max(0, min(found)) if found else None


def device_available(impl: Any) -> int | None:
    """Free bytes on a backend's own device memory, or None for host-memory devices."""
    wp_device = getattr(impl, "wp_device", None)
    if wp_device is not None:
        if not getattr(wp_device, "is_cuda", False):
            return None
        free = getattr(wp_device, "free_memory", None)
        return int(free) if free is not None else int(getattr(wp_device, "total_memory", 0)) or None
    context = getattr(impl, "context", None)
    if context is not None:
        import pyopencl as cl

        device = context.devices[0]
        if device.type & cl.device_type.CPU:
            return None
        return int(device.global_mem_size)
    return None


@dataclass(frozen=True)
class MemoryEstimate:
    """Peak bytes a plan needs: on the host, on the device (0 when the device is the host)."""

    host: int
    device: int
    shared: bool
    """Whether device buffers live in host memory (NumPy, Warp CPU, OpenCL on a CPU)."""

    @property
    def host_total(self) -> int:
        return self.host + (self.device if self.shared else 0)


def estimate(needs: Iterable[str], height: int, width: int, channels: int, image_itemsize: int,
             itemsize: int, impl: Any, host_per_pixel: float = 0.0) -> MemoryEstimate:
    """Peak memory of a plan whose intermediates are ``needs`` on an H×W image.

    ``host_per_pixel``: what the caller adds on the host per pixel (e.g. display copies).
    """
    pixels = height * width
    planes = sum(PLANES.get(n, 0) for n in set(needs))
    buffers = pixels * (planes * itemsize + channels * image_itemsize)
    outputs = pixels * planes * itemsize
    host_side = pixels * (channels * image_itemsize + host_per_pixel)
    if getattr(impl, "name", "") == "numpy":
        host = int(NUMPY_FACTOR * buffers + pixels * NUMPY_EXTRA_BYTES + host_side) + BASE_BYTES
        return MemoryEstimate(host=host, device=0, shared=True)
    device = int(DEVICE_FACTOR * buffers)
    shared = device_available(impl) is None
    return MemoryEstimate(host=int(host_side + outputs) + BASE_BYTES, device=device,
                          shared=shared)


def _gb(n: float) -> str:
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def check_memory(need: MemoryEstimate, impl: Any, what: str) -> None:
    """Raise when ``need`` will not fit in the memory available now."""
    hint = "lower the image size or ask for fewer outputs"
    host = host_available()
    if host is not None and need.host_total > host:
        raise FuraoError(f"{what} needs about {_gb(need.host_total)} of memory but "
                         f"{_gb(host)} is available: {hint}")
    if not need.shared:
        device = device_available(impl)
        if device is not None and need.device > device:
            raise FuraoError(f"{what} needs about {_gb(need.device)} of device memory on "
                             f"{impl.name} but {_gb(device)} is free: {hint}")


#: Fragments of the messages backends raise when an allocation fails.
_OOM_MARKERS = ("out of memory", "mem_object_allocation_failure", "out_of_resources",
                "failed to allocate", "cannot allocate", "outofmemory", "bad_alloc")


def is_out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` is a failed allocation (MemoryError or a backend's own error)."""
    if isinstance(exc, MemoryError):
        return True
    text = f"{type(exc).__name__} {exc}".lower()
    return any(m in text for m in _OOM_MARKERS)

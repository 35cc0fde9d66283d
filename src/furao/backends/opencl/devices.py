"""OpenCL device discovery: which devices exist, which can build kernels, their registry
names and ranks, and the device a backend name selects."""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass

import pyopencl as cl

from ...validation import FuraoError
from .. import DeviceInfo
from ..options import opencl_shape_from_env
from .programs import _state, _states, _states_lock

#: How to get an OpenCL platform (PoCL, a CPU implementation, comes with the extra).
INSTALL_HINT = "pip install 'furao[opencl]'"
#: Registry ranks ("fastest available" order): GPUs, then PoCL's CPU device, then the rest.
RANK_GPU, RANK_POCL, RANK_OTHER = 10, 20, 30
#: Widest SIMD the vectorised kernels use on CPU devices (lanes of one work-item).
MAX_VECTOR_WIDTH = 16
#: The kernel shapes (see the module docstring).
KERNEL_SHAPES = ("cpu", "gpu")
_PROBE_SOURCE = """
__kernel void probe(__global float *a) { a[get_global_id(0)] = cbrt(a[0]) + 1.0f; }
"""

# -- device discovery ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Found:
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
        kind = cl.device_type.to_string(d.type).lower()  # type: ignore[operator]
        return (f"{d.name.strip()} ({kind}, {d.max_compute_units} compute units) on "
                f"{self.platform_name.strip()}, {d.version.strip()}")


_scan_lock = threading.Lock()
_scan: list[Found] | None = None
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


def _discover() -> tuple[list[Found], str]:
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
    found: list[Found] = []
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
        found.append(Found(name=f"opencl:{name}", device=device, platform_name=platform_name,
                            platform_version=platform_version.strip(), usable=not reason,
                            reason=reason, rank=rank, fp64="cl_khr_fp64" in device.extensions))
    return found, ""


def _devices_found() -> tuple[list[Found], str]:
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


def _select(name: str) -> Found:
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


def _from_pyopencl_ctx(found: list[Found]) -> Found:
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


def default_shape(device: cl.Device) -> str:
    """The kernel shape for ``device``: ``FURAO_OPENCL_SHAPE`` if set, else "gpu" on GPUs."""
    forced = opencl_shape_from_env()
    if forced:
        return forced
    return "gpu" if device.type & cl.device_type.GPU else "cpu"



def vector_width(device: cl.Device, double: bool) -> int:
    """SIMD lanes per work-item for the SSAO kernels: the CPU's preferred width, 1 on GPUs."""
    if not device.type & cl.device_type.CPU:
        return 1
    preferred = (device.preferred_vector_width_double if double
                 else device.preferred_vector_width_float)
    width = 1
    while width * 2 <= min(max(int(preferred), 1), MAX_VECTOR_WIDTH):
        width *= 2
    return width



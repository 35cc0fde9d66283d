"""OpenCL programs: per-device context, queue and buffer pool, kernel sources, the ``-D``
options carrying furao's constants, and the cache of built programs and kernels."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import pyopencl as cl
import pyopencl.tools as cl_tools

from ... import colour, direction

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
        folder = resources.files("furao.backends.opencl") / "kernels"
        common = (folder / "common.cl").read_text(encoding="utf-8")
        _sources[program] = common + "\n" + (folder / f"{program}.cl").read_text(encoding="utf-8")
    return _sources[program]


def _literal(value: float, double: bool) -> str:
    text = repr(float(value))
    return f"({text})" if double else f"({text}f)"


def constant_defines(double: bool) -> list[str]:
    """The -D options carrying :mod:`furao.colour`'s constants and Scharr's gradient weights
    of :mod:`furao.direction` (C_* names in the kernels)."""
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
        "SCHARR_CENTRE": direction.SCHARR_CENTRE,
        "SCHARR_SIDE": direction.SCHARR_SIDE,
    }
    for axis, white in zip("XYZ", colour.WHITE_XYZ, strict=True):
        values[f"WHITE_{axis}"] = white
    for r in range(3):
        for c in range(3):
            values[f"RGB2XYZ_{r}{c}"] = colour.RGB_TO_XYZ[r, c]
            values[f"XYZ2RGB_{r}{c}"] = colour.XYZ_TO_RGB[r, c]
    return [f"-DC_{key}={_literal(v, double)}" for key, v in values.items()]


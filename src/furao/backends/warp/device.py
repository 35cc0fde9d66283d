"""Warp's start (once, quietly) and the devices it offers."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Iterator

import warp as wp

from ...validation import FuraoError
from .. import DeviceInfo
from ..options import warp_cache_from_env

#: Rank of the CUDA and CPU devices in the registry's "fastest available" order.
RANK_CUDA = 0
RANK_CPU = 40
#: What Warp's native code prints on a machine without a CUDA driver: expected there (the
#: registry simply lists no CUDA device), so it is not shown.
NO_DRIVER_LINE = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"

_init_lock = threading.Lock()
_initialised = False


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
            wp.config.quiet = True  # type: ignore[attr-defined]
        cache = warp_cache_from_env()
        if cache:
            wp.config.kernel_cache_dir = cache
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


def device_alias(name: str, precision: str) -> str:
    """The Warp device alias ``name`` ("warp", "warp:cpu", "warp:cuda", "warp:cuda:N") means."""
    if precision != "float32":
        raise FuraoError(f"the Warp backend computes in float32 only, not {precision!r}: "
                         "use float32 precision (--precision float32), or the 'numpy' backend for "
                         "float64")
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
    return device

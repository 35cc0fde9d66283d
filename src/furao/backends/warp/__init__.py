"""The Warp backend: every SPEC stage as NVIDIA Warp kernels, float32, on CUDA or the CPU.

Names: ``"warp:cuda:N"`` (one per CUDA device) and ``"warp:cpu"``. Device arrays are
``wp.array`` and stay on the device between stages. Warp is initialised on the first
:func:`devices` / :func:`create` call, quietly; ``FURAO_WARP_CACHE`` chooses the kernel cache
directory (read once, before Warp initialises). Warp runs CPU kernels on one thread, so
"warp:cpu" is a correctness and portability backend, not a fast one.

Modules: :mod:`.device` (start, devices), :mod:`.backend` (the backend class, launchers),
:mod:`.choice` (which SSAO kernel runs, and why), kernels by stage: :mod:`.colour` (stages
1-2), :mod:`.texture` (stage 3), :mod:`.screen` (stage 4, denoise, stage 6),
:mod:`.ssao_common`, :mod:`.ssao_plain`, :mod:`.ssao_quad` and :mod:`.ssao_sao` (stage 5).
"""

from __future__ import annotations

from ...validation import FuraoError
from ..options import WarpOptions
from .backend import WarpBackend
from .device import devices, init

__all__ = ["WarpBackend", "WarpOptions", "create", "devices", "init"]


def create(name: str, precision: str, options: WarpOptions | None = None) -> WarpBackend:
    """The backend for ``name`` ("warp", "warp:cpu", "warp:cuda", "warp:cuda:N")."""
    from .device import device_alias

    if options is not None and not isinstance(options, WarpOptions):
        raise FuraoError(f"options for {name!r} must be furao.backends.WarpOptions, "
                        f"got {type(options).__name__}")
    return WarpBackend(device_alias(name, precision), options or WarpOptions())

"""Per-backend options, frozen, and the one place that reads the environment.

:func:`furao.backends.get` takes ``options=`` (a :class:`WarpOptions` for "warp:…",
:class:`OpenCLOptions` for "opencl:…", None for the defaults); the options are part of the
cache key, so two callers asking for different options get two backend objects and neither
sees the other's choice. Environment variables are read here only:

- ``FURAO_BACKEND``: the backend :func:`furao.backends.get` picks when given no name;
- ``FURAO_WARP_CACHE``: Warp's kernel cache directory (read once, before Warp starts);
- ``FURAO_OPENCL_FAST_MATH=1``: the default of :attr:`OpenCLOptions.fast_math`;
- ``FURAO_OPENCL_SHAPE=cpu|gpu``: the default of :attr:`OpenCLOptions.kernel_shape`.

No environment variable selects a kernel variant: that is what the options are for.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..params import check_flag
from ..validation import FuraoError

BACKEND_ENV = "FURAO_BACKEND"
WARP_CACHE_ENV = "FURAO_WARP_CACHE"
OPENCL_FAST_MATH_ENV = "FURAO_OPENCL_FAST_MATH"
OPENCL_SHAPE_ENV = "FURAO_OPENCL_SHAPE"

#: Warp SSAO kernel families :attr:`WarpOptions.ssao` may name: "auto" (the fastest
#: measured for the estimator and camera), "quad" (tiles of bilinear terms), "fast" (the
#: fast tiled kernel), "tiled" (the first tiled kernel; horizon: its shared-memory tiles),
#: "classes" (the jitter-class kernels: SAO's deinterleaved tiles, horizon's column-class
#: planes in global memory), "plain" (global memory, any camera). Each falls back to the
#: next one that applies (quad → fast → tiled → plain; horizon tiled → classes → plain).
WARP_SSAO_KERNELS = ("auto", "quad", "fast", "tiled", "classes", "plain")
#: OpenCL kernel shapes (see :mod:`furao.backends.opencl`).
OPENCL_SHAPES = ("cpu", "gpu")
#: OpenCL GPU-shape orthographic SSAO kernels, in the order "auto" tries them.
OPENCL_SSAO_TILES = ("quad2", "quad", "texel", "global")


def _whole(owner: str, field: str, value: object, lo: int) -> int:
    if type(value) is not int or value < lo:
        raise FuraoError(f"{owner}.{field} must be a whole number >= {lo}, got {value!r}")
    return value


@dataclass(frozen=True)
class WarpOptions:
    """Options of a Warp backend (all have working defaults)."""

    ssao: str = "auto"
    """SSAO kernel family, one of :data:`WARP_SSAO_KERNELS`."""
    blur_static_taps: int = 25
    """Blur passes of at most this many taps run a kernel compiled for their count (the tap
    loop unrolled); longer ones, or all with 0, loop at run time."""
    denoise_static_size: int = 8
    """Unmasked denoise boxes of at most this size run a kernel compiled for it (0: none)."""
    classes_config: tuple[int, int, int] | None = None
    """(threads per block, blocks per SM, sample-loop unroll) of the class-deinterleaved SAO
    kernel; None: the device's default (CUDA 512, 1, 4; CPU 256, 3, 4)."""

    def __post_init__(self) -> None:
        if self.ssao not in WARP_SSAO_KERNELS:
            raise FuraoError(f"WarpOptions.ssao={self.ssao!r}: use one of "
                             + ", ".join(WARP_SSAO_KERNELS))
        _whole("WarpOptions", "blur_static_taps", self.blur_static_taps, 0)
        _whole("WarpOptions", "denoise_static_size", self.denoise_static_size, 0)
        if self.classes_config is not None:
            config = tuple(self.classes_config)
            ok = len(config) == 3 and all(type(v) is int for v in config)
            if ok:
                threads, blocks, unroll = config
                ok = 32 <= threads <= 512 and 512 % threads == 0 and blocks >= 1 \
                    and unroll in (1, 2, 4)
            if not ok:
                raise FuraoError(f"WarpOptions.classes_config={self.classes_config!r}: threads "
                                 "must divide 512 (32..512), blocks per SM be >= 1 and "
                                 "unroll 1, 2 or 4")


@dataclass(frozen=True)
class OpenCLOptions:
    """Options of an OpenCL backend; None fields take their default from the environment."""

    fast_math: bool | None = None
    """Build with -cl-fast-relaxed-math (results may then leave SPEC's tolerances); default
    ``FURAO_OPENCL_FAST_MATH``, else off."""
    kernel_shape: str | None = None
    """"cpu" or "gpu"; default ``FURAO_OPENCL_SHAPE``, else from the device type."""
    ssao_tile: str = "auto"
    """GPU shape, orthographic SSAO: "auto" (the first of :data:`OPENCL_SSAO_TILES` that
    fits the device's local memory) or one of them (one that does not fit falls back to the
    global kernel). "global" also makes the horizon estimator run its plain kernel."""
    lab_groups: int = 1
    """GPU shape: groups of 4 pixels each work-item of the uint8 L* / L*a*b* kernel converts
    (0: one pixel a work-item, the kernel of other input types)."""
    local_mem: int | None = None
    """Local memory a work-group may use, bytes; None: the device's (smaller values test the
    fallbacks of the tiled kernels)."""

    def __post_init__(self) -> None:
        if self.fast_math is not None:
            object.__setattr__(self, "fast_math",
                               check_flag("OpenCLOptions", "fast_math", self.fast_math))
        if self.kernel_shape is not None and self.kernel_shape not in OPENCL_SHAPES:
            raise FuraoError(f"kernel_shape={self.kernel_shape!r} is not a kernel shape: "
                             "use 'cpu' or 'gpu'")
        if self.ssao_tile != "auto" and self.ssao_tile not in OPENCL_SSAO_TILES:
            raise FuraoError(f"ssao_tile={self.ssao_tile!r} is not an SSAO tile: use 'auto' "
                             f"or one of {', '.join(OPENCL_SSAO_TILES)}")
        _whole("OpenCLOptions", "lab_groups", self.lab_groups, 0)
        if self.local_mem is not None:
            _whole("OpenCLOptions", "local_mem", self.local_mem, 0)

    def resolved(self) -> OpenCLOptions:
        """These options with ``fast_math`` filled in from the environment where None
        (``kernel_shape`` needs the device: :func:`opencl_shape_from_env`)."""
        if self.fast_math is not None:
            return self
        flag = os.environ.get(OPENCL_FAST_MATH_ENV, "").strip().lower()
        return OpenCLOptions(fast_math=flag in ("1", "true", "yes", "on"),
                             kernel_shape=self.kernel_shape, ssao_tile=self.ssao_tile,
                             lab_groups=self.lab_groups, local_mem=self.local_mem)


def backend_from_env() -> str | None:
    """The backend name ``FURAO_BACKEND`` gives, or None when it is unset or empty."""
    return os.environ.get(BACKEND_ENV) or None


def warp_cache_from_env() -> str | None:
    """The kernel cache directory ``FURAO_WARP_CACHE`` names (absolute), or None."""
    cache = os.environ.get(WARP_CACHE_ENV)
    return os.path.abspath(os.path.expanduser(cache)) if cache else None


def opencl_shape_from_env() -> str | None:
    """The kernel shape ``FURAO_OPENCL_SHAPE`` forces, or None when unset."""
    forced = os.environ.get(OPENCL_SHAPE_ENV, "").strip().lower()
    if not forced:
        return None
    if forced not in OPENCL_SHAPES:
        raise FuraoError(f"{OPENCL_SHAPE_ENV}={forced!r} is not a kernel shape: "
                         "use 'cpu' or 'gpu'")
    return forced


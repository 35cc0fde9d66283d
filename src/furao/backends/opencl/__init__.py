"""The OpenCL backend: every SPEC stage as OpenCL C kernels (``kernels/*.cl``), via PyOpenCL.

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

Modules: :mod:`.devices` (discovery, names, selection), :mod:`.programs` (contexts, sources,
the program and kernel cache), :mod:`.backend` (the backend class and its launchers),
``kernels/*.cl`` (the OpenCL C sources: ``common.cl`` prepended to each program).
"""

from __future__ import annotations

import pyopencl as cl
import pyopencl.array as cla

from ..options import OPENCL_FAST_MATH_ENV as FAST_MATH_ENV
from ..options import OPENCL_SHAPE_ENV as SHAPE_ENV
from ..options import OpenCLOptions
from .backend import (
    BLUR_ROWS,
    LOCAL_1D,
    LOCAL_2D,
    OpenCLBackend,
)
from .devices import (
    INSTALL_HINT,
    KERNEL_SHAPES,
    MAX_VECTOR_WIDTH,
    RANK_GPU,
    RANK_OTHER,
    RANK_POCL,
    Found,
    _devices_found,
    _select,
    _slug,
    default_shape,
    devices,
    refresh,
)
from .programs import constant_defines
from .ssao import SSAO_TILES, TILE_H, TILE_W

__all__ = ["BLUR_ROWS", "FAST_MATH_ENV", "INSTALL_HINT", "KERNEL_SHAPES",
           "LOCAL_1D", "LOCAL_2D", "MAX_VECTOR_WIDTH", "RANK_GPU", "RANK_OTHER", "RANK_POCL",
           "SHAPE_ENV", "SSAO_TILES", "TILE_H", "TILE_W", "Found", "OpenCLBackend",
           "OpenCLOptions", "_devices_found", "_select", "_slug", "cl", "cla",
           "constant_defines", "create", "default_shape", "devices", "refresh"]


def create(name: str, precision: str, options: OpenCLOptions | None = None, *,
           fast_math: bool | None = None, kernel_shape: str | None = None) -> OpenCLBackend:
    """The OpenCL backend on the device ``name`` names, at ``precision``.

    ``options`` (:class:`~furao.backends.options.OpenCLOptions`) set the build and the kernel
    shape; ``fast_math`` and ``kernel_shape``, when given, override its fields.
    ``fast_math`` (default: the ``FURAO_OPENCL_FAST_MATH`` environment variable) builds with
    ``-cl-fast-relaxed-math``; results may then leave SPEC's tolerances. ``kernel_shape``
    ("cpu" or "gpu"; default: ``FURAO_OPENCL_SHAPE``, else from the device type) picks the
    kernels' shape.
    """
    options = (options or OpenCLOptions()).resolved()
    fast = options.fast_math if fast_math is None else fast_math
    shape = options.kernel_shape if kernel_shape is None else kernel_shape
    return OpenCLBackend(_select(name), precision, fast_math=bool(fast), kernel_shape=shape,
                         options=options)

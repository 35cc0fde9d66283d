# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Shared pieces of the Warp kernels: colour constants, the variant cache, device functions.

Kernels whose options turn work off (edge mode, mask, camera kind, estimator, specular term…)
come from ``*_kernel(...)`` factories that build each variant once, with the options as
compile-time constants (``wp.static``), and cache it (:func:`variant`). Every constant of the
colour formulas is read from :mod:`furao.colour` through ``wp.constant``.
"""

import threading
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import warp as wp

from ... import colour
from ...replay import NotWarm

T = TypeVar("T")

# -- constants (all read from furao.colour) ------------------------------------------------

_M = colour.RGB_TO_XYZ
_MI = colour.XYZ_TO_RGB
_WH = colour.WHITE_XYZ
RGB_TO_XYZ = wp.constant(wp.mat33(*[float(v) for v in _M.ravel()]))
XYZ_TO_RGB = wp.constant(wp.mat33(*[float(v) for v in _MI.ravel()]))
WHITE = wp.constant(wp.vec3(float(_WH[0]), float(_WH[1]), float(_WH[2])))
Y_ROW = wp.constant(wp.vec3(float(_M[1, 0]), float(_M[1, 1]), float(_M[1, 2])))
INV_YN = wp.constant(float(1.0 / _WH[1]))
LAB_DELTA = wp.constant(float(colour.LAB_DELTA))
LAB_EPSILON = wp.constant(float(colour.LAB_EPSILON))
LAB_SLOPE = wp.constant(float(colour.LAB_SLOPE))
LAB_OFFSET = wp.constant(float(colour.LAB_OFFSET))
SRGB_DECODE_BREAK = wp.constant(float(colour.SRGB_DECODE_BREAK))
SRGB_ENCODE_BREAK = wp.constant(float(colour.SRGB_ENCODE_BREAK))
SRGB_LINEAR_SLOPE = wp.constant(float(colour.SRGB_LINEAR_SLOPE))
SRGB_GAMMA = wp.constant(float(colour.SRGB_GAMMA))
SRGB_INV_GAMMA = wp.constant(float(1.0 / colour.SRGB_GAMMA))
SRGB_A = wp.constant(float(colour.SRGB_A))
SRGB_ONE_A = wp.constant(float(1.0 + colour.SRGB_A))


#: No adjoint kernels: nothing here is differentiated, and skipping them halves compile time.
OPTIONS = {"enable_backward": False}
wp.set_module_options(OPTIONS)

_cache: dict[tuple[Any, ...], Any] = {}


def variant(key: tuple[Any, ...], build: Callable[[], Any]) -> Any:
    """The kernel ``build()`` makes for ``key``, built once per process."""
    kernel = _cache.get(key)
    if kernel is None:
        kernel = build()
        _cache[key] = kernel
    return kernel


#: Entries a :func:`per_sample_set` cache keeps (the least recently used goes first).
SAMPLE_CACHE_SIZE = 16


class _Ledger(threading.local):
    kept: list[Any] | None = None


_recording = _Ledger()
_cache_lock = threading.RLock()


@contextmanager
def noting_cached() -> Iterator[list[Any]]:
    """While inside (a frame being recorded, :mod:`furao.replay`), every value a launch takes
    from a :func:`cached` cache is appended to the yielded list, and a miss raises
    :class:`furao.replay.NotWarm`. A CUDA graph holds raw pointers only, so its recording
    must hold the device tables it reads (a cache may drop them), and a table uploaded from
    host memory cannot be part of one."""
    outer = _recording.kept
    kept: list[Any] = []
    _recording.kept = kept
    try:
        yield kept
    finally:
        _recording.kept = outer
        if outer is not None:  # a recording inside another: the outer one reads these too
            outer.extend(kept)


def cached(cache: dict[Any, T], key: Hashable, make: Callable[[], T], size: int,
           valid: Callable[[T], bool] | None = None) -> T:
    """``cache[key]`` (device tables or buffers), made by ``make()`` where it is missing or
    not ``valid``. The cache keeps ``size`` entries: a new one drops the least recently used,
    so an entry stays while fewer than ``size`` other keys are used after it. Inside
    :func:`noting_cached` the value is noted and a miss refused. Thread-safe: one lock for
    every cache (a backend is shared by the threads that ask for it by name)."""
    with _cache_lock:
        value = cache.get(key)
        if value is None or (valid is not None and not valid(value)):
            if _recording.kept is not None:
                raise NotWarm(f"a device table the frame's first run did not leave ({key!r})")
            value = make()
            cache.pop(key, None)
            while len(cache) >= size:
                del cache[next(iter(cache))]
        else:
            del cache[key]  # put back last: the order of ``cache`` is that of use
        cache[key] = value
        if _recording.kept is not None:
            _recording.kept.append(value)
        return value


def per_sample_set(cache: dict[Any, tuple[Any, Any]], key: tuple[Any, ...], samples: Any,
                   make: Callable[[], Any]) -> Any:
    """``make()`` (device tables of a sample set), :func:`cached` under
    ``(id(samples), *key)``: a hit counts only while the cached entry holds that very sample
    set (ids are reused)."""
    return cached(cache, (id(samples), *key), lambda: (samples, make()), SAMPLE_CACHE_SIZE,
                  lambda entry: entry[0] is samples)[1]


def variant_count() -> int:
    """How many generated kernel variants exist (for tests of the no-recompile rule)."""
    return len(_cache)


# -- shared device functions ----------------------------------------------------------------


@wp.func
def pixel_vec3(a: wp.array3d(dtype=float), y: int, x: int) -> wp.vec3:
    """The three channels of pixel (x, y) of an (H, W, 3) array."""
    return wp.vec3(a[y, x, 0], a[y, x, 1], a[y, x, 2])


@wp.func
def srgb_decode(c: float) -> float:
    if c <= SRGB_DECODE_BREAK:
        return c / SRGB_LINEAR_SLOPE
    return wp.pow((c + SRGB_A) / SRGB_ONE_A, SRGB_GAMMA)


@wp.func
def srgb_encode(c: float) -> float:
    if c <= SRGB_ENCODE_BREAK:
        return c * SRGB_LINEAR_SLOPE
    return SRGB_ONE_A * wp.pow(c, SRGB_INV_GAMMA) - SRGB_A


@wp.func
def lab_f(t: float) -> float:
    if t > LAB_EPSILON:
        return wp.cbrt(t)
    return t * LAB_SLOPE + LAB_OFFSET


@wp.func
def lab_f_inverse(f: float) -> float:
    if f > LAB_DELTA:
        return f * f * f
    return (f - LAB_OFFSET) / LAB_SLOPE


@wp.func
def lstar_of_y(y: float) -> float:
    return 116.0 * lab_f(y * INV_YN) - 16.0


@wp.func
def lab_of_rgb(rgb: wp.vec3) -> wp.vec3:
    xyz = RGB_TO_XYZ * rgb
    fx = lab_f(xyz[0] / WHITE[0])
    fy = lab_f(xyz[1] / WHITE[1])
    fz = lab_f(xyz[2] / WHITE[2])
    return wp.vec3(116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz))


@wp.func
def clamp_index(i: int, n: int) -> int:
    return wp.clamp(i, 0, n - 1)


@wp.func
def wrap_index(i: int, n: int) -> int:
    # indices already in range (nearly all) skip the two integer divisions
    if i >= 0 and i < n:
        return i
    return ((i % n) + n) % n


@wp.func
def smoothstep01(x: float) -> float:
    t = wp.clamp(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def address_of(wrap: bool) -> Any:
    return wrap_index if wrap else clamp_index


def bilinear_of(wrap: bool) -> Any:
    """Bilinear sample of a plane at pixel coordinates (u, v), SPEC's conventions."""
    address = address_of(wrap)

    @wp.func
    def bilinear(plane: wp.array2d(dtype=float), u: float, v: float) -> float:
        h = plane.shape[0]
        w = plane.shape[1]
        x = u - 0.5
        y = v - 0.5
        x0 = wp.floor(x)
        y0 = wp.floor(y)
        wx = x - x0
        wy = y - y0
        if wp.static(wrap):
            x0 = x0 - float(w) * wp.floor(x0 / float(w))
            y0 = y0 - float(h) * wp.floor(y0 / float(h))
        else:
            x0 = wp.clamp(x0, -1.0, float(w))
            y0 = wp.clamp(y0, -1.0, float(h))
        xi = int(x0)
        yi = int(y0)
        xa = address(xi, w)
        xb = address(xi + 1, w)
        ya = address(yi, h)
        yb = address(yi + 1, h)
        top = plane[ya, xa] * (1.0 - wx) + plane[ya, xb] * wx
        bottom = plane[yb, xa] * (1.0 - wx) + plane[yb, xb] * wx
        return top * (1.0 - wy) + bottom * wy

    return bilinear


# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""NVIDIA Warp kernels of every SPEC stage, float32, shared by "warp:cpu" and "warp:cuda:N".

Fixed kernels are defined here at import; kernels whose options turn work off (edge mode,
mask, camera kind, estimator, specular term…) come from ``*_kernel(...)`` factories that build
each variant once, with the options as compile-time constants (``wp.static``), and cache it.
Every constant of the colour formulas is read from :mod:`furao.colour` through ``wp.constant``.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
import warp as wp

from .. import colour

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

#: Tile of the shared-memory SSAO: a block of TILE_H × TILE_W pixels on TILE_THREADS threads.
TILE_H = 16
TILE_W = 32
TILE_THREADS = 256
#: Aprons (pixels) the tiled SSAO is compiled for; a larger screen radius uses the plain kernel.
APRONS = tuple(range(4, 33, 2))

#: No adjoint kernels: nothing here is differentiated, and skipping them halves compile time.
_OPTIONS = {"enable_backward": False}
wp.set_module_options(_OPTIONS)

_cache: dict[tuple[Any, ...], Any] = {}


def _variant(key: tuple[Any, ...], build: Callable[[], Any]) -> Any:
    """The kernel ``build()`` makes for ``key``, built once per process."""
    kernel = _cache.get(key)
    if kernel is None:
        kernel = build()
        _cache[key] = kernel
    return kernel


def variant_count() -> int:
    """How many generated kernel variants exist (for tests of the no-recompile rule)."""
    return len(_cache)


# -- shared device functions ----------------------------------------------------------------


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


def _address(wrap: bool) -> Any:
    return wrap_index if wrap else clamp_index


def _bilinear(wrap: bool) -> Any:
    """Bilinear sample of a plane at pixel coordinates (u, v), SPEC's conventions."""
    address = _address(wrap)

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


# -- stages 1-2: decode and Lab --------------------------------------------------------------


def lab_kernel(dtype: Any, scale: float, grey: bool, linear: bool, lstar_only: bool,
               use_lut: bool = False) -> Any:
    """Generic decode + L* (and a*b* unless ``lstar_only``) over an (H, W, C) image.

    ``use_lut`` (uint8 only) decodes through the byte → value table instead of the formula.
    """

    def build() -> Any:
        inv = 1.0 / scale

        @wp.func
        def decode(v: float, lut: wp.array(dtype=float)) -> float:
            if wp.static(use_lut):
                return lut[int(v)]
            c = v * inv
            if wp.static(linear):
                return c
            return srgb_decode(c)

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def lab(image: wp.array3d(dtype=dtype), lut: wp.array(dtype=float),
                lstar: wp.array2d(dtype=float), ab: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(grey):
                g = decode(float(image[y, x, 0]), lut)
                rgb = wp.vec3(g, g, g)
            else:
                rgb = wp.vec3(decode(float(image[y, x, 0]), lut),
                              decode(float(image[y, x, 1]), lut),
                              decode(float(image[y, x, 2]), lut))
            if wp.static(lstar_only):
                if wp.static(grey):
                    lstar[y, x] = lstar_of_y(rgb[0])
                else:
                    lstar[y, x] = lstar_of_y(wp.dot(Y_ROW, rgb))
            else:
                lab_v = lab_of_rgb(rgb)
                lstar[y, x] = lab_v[0]
                ab[y, x, 0] = lab_v[1]
                ab[y, x, 1] = lab_v[2]

        return lab

    return _variant(("lab", str(dtype), scale, grey, linear, lstar_only, use_lut), build)


@wp.func
def word_byte(words: wp.array(dtype=wp.uint32), k: int, base: int) -> int:
    """Byte k (0..4·channels−1, little-endian) of the words from ``base`` on."""
    word = words[base + k // 4]
    return int((word >> wp.uint32(8 * (k % 4))) & wp.uint32(255))


def lstar_u8_kernel(channels: int, arithmetic: int = 0, linear: bool = False) -> Any:
    """L* of a uint8 image, 4 pixels per thread: ``channels`` 32-bit words in, 4 floats out.

    ``lut`` maps a byte to its decoded (sRGB or linear) value, so no transfer function runs
    per pixel. ``arithmetic`` > 0 decodes the first that many of R, G, B by arithmetic
    instead (the sRGB power as fast-math exp2/log2: SFU work instead of table reads; ``linear``
    says which transfer function, compiled in), and takes CIE f's cube root and branch as
    exp2/log2 and a select.
    """

    def build() -> Any:
        byte = word_byte
        inv255 = 1.0 / 255.0

        @wp.func
        def decode(code: int) -> float:
            c = float(code) * inv255
            if wp.static(linear):
                return c
            return wp.where(c <= SRGB_DECODE_BREAK, c * (1.0 / SRGB_LINEAR_SLOPE),
                            wp.pow((c + SRGB_A) * (1.0 / SRGB_ONE_A), SRGB_GAMMA))

        @wp.func
        def channel(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float), base: int,
                    k: int, index: int) -> float:
            if wp.static(arithmetic > 0):
                if index < arithmetic:
                    return decode(byte(words, k, base))
            return lut[byte(words, k, base)]

        @wp.func
        def one(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float), base: int,
                p: int) -> float:
            if wp.static(channels < 3):
                yv = channel(words, lut, base, p * channels, 0)
            else:
                yv = (Y_ROW[0] * channel(words, lut, base, p * channels, 0)
                      + Y_ROW[1] * channel(words, lut, base, p * channels + 1, 1)
                      + Y_ROW[2] * channel(words, lut, base, p * channels + 2, 2))
            if wp.static(arithmetic > 0):
                t = yv * INV_YN
                f = wp.where(t > LAB_EPSILON, wp.pow(t, 1.0 / 3.0),
                             t * LAB_SLOPE + LAB_OFFSET)
                return 116.0 * f - 16.0
            return lstar_of_y(yv)

        options = {**_OPTIONS, "fast_math": arithmetic > 0}

        @wp.kernel(module="unique", module_options=options)
        def lstar4(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                   out: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            base = t * channels
            out[t] = wp.vec4(one(words, lut, base, 0), one(words, lut, base, 1),
                             one(words, lut, base, 2), one(words, lut, base, 3))

        return lstar4

    key = ("lstar_u8", channels) + ((arithmetic, linear) if arithmetic else ())
    return _variant(key, build)


@wp.func
def pixel_codes(words: wp.array(dtype=wp.uint32), p: int, channels: int) -> wp.vec3i:
    """The R, G, B byte codes of pixel p of a uint8 image seen as 32-bit words, read from the
    one or two words that hold its ``channels`` bytes (grey: the one code three times)."""
    first = p * channels
    low = wp.uint64(words[first >> 2])
    pair = low | (wp.uint64(words[(first + channels - 1) >> 2]) << wp.uint64(32))
    shift = wp.uint64(8 * (first & 3))
    c0 = int((pair >> shift) & wp.uint64(255))
    if channels < 3:
        return wp.vec3i(c0, c0, c0)
    return wp.vec3i(c0, int((pair >> (shift + wp.uint64(8))) & wp.uint64(255)),
                    int((pair >> (shift + wp.uint64(16))) & wp.uint64(255)))


def lstar_u8_words_kernel(channels: int) -> Any:
    """L* of a uint8 image, 1 pixel per thread from the words that hold its bytes
    (:func:`pixel_codes`): a warp's loads and its stores are each one contiguous run (the
    4-pixel kernel's loads and stores stride 4·``channels`` and 16 bytes across a warp)."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def lstar1w(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                    out: wp.array(dtype=float)):
            p = wp.tid()
            c = pixel_codes(words, p, channels)
            if wp.static(channels < 3):
                yv = lut[c[0]]
            else:
                yv = Y_ROW[0] * lut[c[0]] + Y_ROW[1] * lut[c[1]] + Y_ROW[2] * lut[c[2]]
            out[p] = lstar_of_y(yv)

        return lstar1w

    return _variant(("lstar_u8_words", channels), build)


def lab_u8_words_kernel(channels: int) -> Any:
    """L* and a*b* of a uint8 image, 1 pixel per thread from the words that hold its bytes
    (:func:`pixel_codes`); L* one float and a*b* one pair a thread."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def lab1w(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                  lstar: wp.array(dtype=float), ab: wp.array(dtype=wp.vec2)):
            p = wp.tid()
            c = pixel_codes(words, p, channels)
            lab_v = lab_of_rgb(wp.vec3(lut[c[0]], lut[c[1]], lut[c[2]]))
            lstar[p] = lab_v[0]
            ab[p] = wp.vec2(lab_v[1], lab_v[2])

        return lab1w

    return _variant(("lab_u8_words", channels), build)


def lab_u8_kernel(channels: int) -> Any:
    """L* and a*b* of a uint8 image, 4 pixels per thread: ``channels`` 32-bit words in, one
    vec4 of L* and two of interleaved a*b* out (decode through ``lut`` as
    :func:`lstar_u8_kernel`)."""

    def build() -> Any:
        @wp.func
        def rgb(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float), base: int,
                p: int) -> wp.vec3:
            if wp.static(channels < 3):
                g = lut[word_byte(words, p * channels, base)]
                return wp.vec3(g, g, g)
            return wp.vec3(lut[word_byte(words, p * channels, base)],
                           lut[word_byte(words, p * channels + 1, base)],
                           lut[word_byte(words, p * channels + 2, base)])

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def lab4(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                 lstar: wp.array(dtype=wp.vec4), ab: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            base = t * channels
            c0 = lab_of_rgb(rgb(words, lut, base, 0))
            c1 = lab_of_rgb(rgb(words, lut, base, 1))
            c2 = lab_of_rgb(rgb(words, lut, base, 2))
            c3 = lab_of_rgb(rgb(words, lut, base, 3))
            lstar[t] = wp.vec4(c0[0], c1[0], c2[0], c3[0])
            ab[2 * t] = wp.vec4(c0[1], c0[2], c1[1], c1[2])
            ab[2 * t + 1] = wp.vec4(c2[1], c2[2], c3[1], c3[2])

        return lab4

    return _variant(("lab_u8", channels), build)


def lstar_u8x16_kernel(channels: int) -> Any:
    """L* of a uint8 image, 16 pixels per thread (4·``channels`` words in, 16 floats out)."""

    def build() -> Any:
        nw = 4 * channels  # 32-bit words per thread

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def lstar16(words: wp.array(dtype=wp.vec4ui), lut: wp.array(dtype=float),
                    out: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            w = wp.vector(length=nw, dtype=wp.uint32)
            for j in range(channels):
                v = words[t * channels + j]
                w[4 * j] = v[0]
                w[4 * j + 1] = v[1]
                w[4 * j + 2] = v[2]
                w[4 * j + 3] = v[3]
            for q in range(4):
                ls = wp.vec4()
                for p in range(4):
                    k = (4 * q + p) * channels
                    b0 = int((w[k // 4] >> wp.uint32(8 * (k % 4))) & wp.uint32(255))
                    if wp.static(channels < 3):
                        yv = lut[b0]
                    else:
                        b1 = int((w[(k + 1) // 4] >> wp.uint32(8 * ((k + 1) % 4)))
                                 & wp.uint32(255))
                        b2 = int((w[(k + 2) // 4] >> wp.uint32(8 * ((k + 2) % 4)))
                                 & wp.uint32(255))
                        yv = Y_ROW[0] * lut[b0] + Y_ROW[1] * lut[b1] + Y_ROW[2] * lut[b2]
                    ls[p] = lstar_of_y(yv)
                out[4 * t + q] = ls

        return lstar16

    return _variant(("lstar_u8x16", channels), build)


# -- stage 3: height, blur, albedo ------------------------------------------------------------


def height_kernel(invert: bool, normalize: bool) -> Any:
    """h = L*/100, optionally 1 − h, optionally (h − lo)/(hi − lo) with lo, hi on the device."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def height(lstar: wp.array2d(dtype=float), bounds: wp.array(dtype=float),
                   out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = lstar[y, x] / 100.0
            if wp.static(invert):
                h = 1.0 - h
            if wp.static(normalize):
                lo = bounds[0]
                hi = bounds[1]
                if hi > lo:
                    h = (h - lo) / (hi - lo)
            out[y, x] = h

        return height

    return _variant(("height", invert, normalize), build)


@wp.kernel
def reset_bounds(bounds: wp.array(dtype=float)):
    """bounds = (+inf, −inf): the identity of the min–max reduction."""
    bounds[0] = float(wp.inf)
    bounds[1] = float(-wp.inf)


@wp.kernel
def height_bounds(lstar: wp.array(dtype=float), invert: int, per_thread: int,
                  bounds: wp.array(dtype=float)):
    """Min and max of h = L*/100 (or 1 − h) into bounds[0], bounds[1] (preset to ±inf)."""
    t = wp.tid()
    n = lstar.shape[0]
    lo = float(wp.inf)
    hi = float(-wp.inf)
    start = t * per_thread
    for i in range(start, wp.min(start + per_thread, n)):
        h = lstar[i] / 100.0
        if invert != 0:
            h = 1.0 - h
        lo = wp.min(lo, h)
        hi = wp.max(hi, h)
    wp.atomic_min(bounds, 0, lo)
    wp.atomic_max(bounds, 1, hi)


#: Most taps a blur pass is compiled for as a fixed, unrolled count (larger: a runtime loop).
BLUR_STATIC_TAPS = 25
#: Outputs per thread of the fixed-count blur passes (consecutive along the pass's axis).
BLUR_OUTPUTS = 4


def blur_kernel(wrap: bool, vertical: bool, taps: int = 0) -> Any:
    """One pass of the separable blur: taps along x (rows) or y (columns).

    ``taps`` > 0 compiles the pass for exactly that many taps (one module per count, so per
    radius): a thread computes BLUR_OUTPUTS consecutive outputs along the pass from one
    window of taps + BLUR_OUTPUTS − 1 loads, loops unrolled (launch over
    (H, ceil(W / BLUR_OUTPUTS)) for rows, (ceil(H / BLUR_OUTPUTS), W) for columns). 0 loops
    over ``weights.shape[0]`` at run time, one output a thread (launch over (H, W)).
    """

    def build() -> Any:
        address = _address(wrap)
        if taps > 0:
            return _blur_fixed(address, vertical, taps)

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def blur(src: wp.array2d(dtype=float), weights: wp.array(dtype=float),
                 dst: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = src.shape[0]
            w = src.shape[1]
            n = weights.shape[0]
            r = n // 2
            acc = float(0.0)
            if wp.static(vertical):
                if y >= r and y + r < h:  # the window inside the image: no addressing
                    for k in range(n):
                        acc += src[y + k - r, x] * weights[k]
                else:
                    for k in range(n):
                        acc += src[address(y + k - r, h), x] * weights[k]
            else:
                if x >= r and x + r < w:
                    for k in range(n):
                        acc += src[y, x + k - r] * weights[k]
                else:
                    for k in range(n):
                        acc += src[y, address(x + k - r, w)] * weights[k]
            dst[y, x] = acc

        return blur

    return _variant(("blur", wrap, vertical, taps), build)


def _blur_fixed(address: Any, vertical: bool, taps: int) -> Any:
    """The fixed-count blur pass of :func:`blur_kernel` (``address``: the edge addressing)."""
    outs = BLUR_OUTPUTS
    span = taps + outs - 1  # the window a thread loads
    r = taps // 2

    @wp.kernel(module="unique",
               module_options={**_OPTIONS, "max_unroll": max(span, 16)})
    def blur_fixed(src: wp.array2d(dtype=float), weights: wp.array(dtype=float),
                   dst: wp.array2d(dtype=float)):
        i, j = wp.tid()
        h = src.shape[0]
        w = src.shape[1]
        # (y, x) of the thread's first output; along the pass it has `outs` of them
        y = i
        x = j * outs
        n = w
        first = x
        if wp.static(vertical):
            y = i * outs
            x = j
            n = h
            first = y
        acc = wp.vector(length=outs, dtype=float)
        if first >= r and first + outs - 1 + r < n:  # the window inside the image
            win = wp.vector(length=span, dtype=float)
            for k in range(span):
                if wp.static(vertical):
                    win[k] = src[y - r + k, x]
                else:
                    win[k] = src[y, x - r + k]
            for k in range(taps):
                wk = weights[k]
                for o in range(outs):
                    acc[o] += win[k + o] * wk
        else:
            for o in range(outs):
                for k in range(taps):
                    c = address(first + o + k - r, n)
                    if wp.static(vertical):
                        acc[o] += src[c, x] * weights[k]
                    else:
                        acc[o] += src[y, c] * weights[k]
        for o in range(outs):
            if first + o < n:
                if wp.static(vertical):
                    dst[y + o, x] = acc[o]
                else:
                    dst[y, x + o] = acc[o]

    return blur_fixed


@wp.kernel
def albedo_kernel(lstar: wp.array2d(dtype=float), ab: wp.array3d(dtype=float),
                  out: wp.array3d(dtype=float)):
    """Lab(L*_blurred, a*, b*) → linear RGB, negatives clamped to 0."""
    y, x = wp.tid()
    fy = (lstar[y, x] + 16.0) / 116.0
    fx = fy + ab[y, x, 0] / 500.0
    fz = fy - ab[y, x, 1] / 200.0
    xyz = wp.vec3(lab_f_inverse(fx) * WHITE[0], lab_f_inverse(fy) * WHITE[1],
                  lab_f_inverse(fz) * WHITE[2])
    rgb = XYZ_TO_RGB * xyz
    out[y, x, 0] = wp.max(rgb[0], 0.0)
    out[y, x, 1] = wp.max(rgb[1], 0.0)
    out[y, x, 2] = wp.max(rgb[2], 0.0)


# -- stage 4: surfaces ------------------------------------------------------------------------


def texture_surface_kernel(wrap: bool) -> Any:
    """Depth z0 − s·h (as base + s·(1 − h), base = z0 − s) and the height-map normals
    normalize(−s·∂h/∂x, −s·∂h/∂y, −1)."""

    def build() -> Any:
        address = _address(wrap)

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def surface(height: wp.array2d(dtype=float), s: float, base: float,
                    depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float)):
            y, x = wp.tid()
            h = height.shape[0]
            w = height.shape[1]
            gx = s * ((height[y, address(x + 1, w)] - height[y, address(x - 1, w)]) / 2.0)
            gy = s * ((height[address(y + 1, h), x] - height[address(y - 1, h), x]) / 2.0)
            # scaled by its largest component so that a huge s never overflows |n|²
            big = wp.max(wp.max(wp.abs(gx), wp.abs(gy)), 1.0)
            n = wp.vec3(-gx / big, -gy / big, -1.0 / big)
            n = n / wp.length(n)
            # z0 − s·h as (z0 − s) + s·(1 − h): exact base, depth >= 1 even for s >= 2^24
            depth[y, x] = base + s * (1.0 - height[y, x])
            normals[y, x, 0] = n[0]
            normals[y, x, 1] = n[1]
            normals[y, x, 2] = n[2]

        return surface

    return _variant(("texture_surface", wrap), build)


def sample_uv_kernel(masked: bool) -> Any:
    """Bilinear wrap lookup of a (Ht, Wt, C) texture at x = u·s·Wt, y = (1 − v·s)·Ht."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def sample_uv(tex: wp.array3d(dtype=float), uv: wp.array3d(dtype=float),
                      mask: wp.array2d(dtype=wp.uint8), s: float,
                      out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            ht = tex.shape[0]
            wt = tex.shape[1]
            nc = tex.shape[2]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    for c in range(nc):
                        out[y, x, c] = 0.0
                    return
            fu = uv[y, x, 0] * s * float(wt) - 0.5
            fv = (1.0 - uv[y, x, 1] * s) * float(ht) - 0.5
            x0 = wp.floor(fu)
            y0 = wp.floor(fv)
            wx = fu - x0
            wy = fv - y0
            x0 = x0 - float(wt) * wp.floor(x0 / float(wt))
            y0 = y0 - float(ht) * wp.floor(y0 / float(ht))
            xa = wrap_index(int(x0), wt)
            xb = wrap_index(int(x0) + 1, wt)
            ya = wrap_index(int(y0), ht)
            yb = wrap_index(int(y0) + 1, ht)
            for c in range(nc):
                top = tex[ya, xa, c] * (1.0 - wx) + tex[ya, xb, c] * wx
                bottom = tex[yb, xa, c] * (1.0 - wx) + tex[yb, xb, c] * wx
                out[y, x, c] = top * (1.0 - wy) + bottom * wy

        return sample_uv

    return _variant(("sample_uv", masked), build)


def displace_kernel(masked: bool) -> Any:
    """Mesh view: depth − s·h·|n_z| on unmasked pixels."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def displace(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                     height: wp.array2d(dtype=float), mask: wp.array2d(dtype=wp.uint8),
                     s: float, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            d = depth[y, x]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = d
                    return
            out[y, x] = d - s * height[y, x] * wp.abs(normals[y, x, 2])

        return displace

    return _variant(("displace", masked), build)


# -- stage 5: SSAO ----------------------------------------------------------------------------


@wp.struct
class Cam:
    """Camera and estimator constants of one SSAO launch (view-space units, pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    near: float
    pixel: float
    radius: float
    bias: float
    inv_r: float
    """1/R: SAO works on v/R so that no R² appears (it would overflow for huge R)."""
    bias_r: float
    """SAO: β/R."""
    scale: float
    """SAO: intensity·5/(N·R)."""
    power: float


@wp.func
def tangent_of(n: wp.vec3, r: wp.vec3) -> wp.vec3:
    """T = normalize(r − n(r·n)), or wp.vec3(0) when that is shorter than 1e-6."""
    t = r - n * wp.dot(r, n)
    length = wp.length(t)
    if length >= 1e-6:
        return t / length
    return wp.vec3(0.0)


@wp.func
def frame_tangent(n: wp.vec3, c: float, s: float) -> wp.vec3:
    """The tangent of SPEC's frame with its (1, 0, 0) and (0, 1, 0) fallbacks."""
    t = tangent_of(n, wp.vec3(c, s, 0.0))
    if wp.length_sq(t) == 0.0:
        t = tangent_of(n, wp.vec3(1.0, 0.0, 0.0))
        if wp.length_sq(t) == 0.0:
            t = tangent_of(n, wp.vec3(0.0, 1.0, 0.0))
    return t


@wp.func
def sao_term(vv: float, vn: float, bias_r: float) -> float:
    """One SAO sample in the normalised form: vv = |v/R|², vn = (v/R)·n; 0 outside R."""
    if vv < 1.0:
        fall = 1.0 - vv
        return fall * fall * fall * wp.max((vn - bias_r) / (vv + 0.01), 0.0)
    return 0.0


@wp.func
def sao_finish(total: float, cam: Cam) -> float:
    """A = clamp(1 − intensity·5/(N·R)·Σ, 0, 1)^power (nothing sampled stays A = 1)."""
    occlusion = float(0.0)
    if total > 0.0:
        occlusion = cam.scale * total
    a = wp.clamp(1.0 - occlusion, 0.0, 1.0)
    if cam.power != 1.0:
        a = wp.pow(a, cam.power)
    return a


def ssao_plain_kernel(method: str, perspective: bool, masked: bool, wrap: bool) -> Any:
    """SSAO, one thread per pixel, bilinear depth reads from global memory (any camera)."""

    def build() -> Any:
        bilinear = _bilinear(wrap)
        hemisphere = method == "hemisphere"

        @wp.func
        def position(u: float, v: float, z: float, cam: Cam) -> wp.vec3:
            if wp.static(perspective):
                return wp.vec3((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z)
            return wp.vec3(u * cam.pixel, v * cam.pixel, z)

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def ssao(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            rot = rotation[(y % 4) * 4 + x % 4]
            cxp = float(x) + 0.5
            cyp = float(y) + 0.5
            p = position(cxp, cyp, depth[y, x], cam)
            count = offsets.shape[0]
            total = float(0.0)
            if wp.static(hemisphere):
                t = frame_tangent(n, rot[0], rot[1])
                b = wp.cross(n, t)
                for i in range(count):
                    k = offsets[i]
                    s = p + (t * k[0] + b * k[1] + n * k[2]) * cam.radius
                    sz = s[2]
                    if wp.static(perspective):
                        safe = wp.max(sz, cam.near)
                        u = cam.fx * s[0] / safe + cam.cx
                        v = cam.fy * s[1] / safe + cam.cy
                    else:
                        u = s[0] / cam.pixel
                        v = s[1] / cam.pixel
                    zs = bilinear(depth, u, v)
                    occluded = zs <= sz - cam.bias
                    if wp.static(perspective):
                        occluded = occluded and sz > cam.near
                    if occluded:
                        dz = wp.abs(p[2] - zs)
                        weight = float(1.0)
                        if dz > cam.radius:
                            weight = smoothstep01(cam.radius / dz)
                        total += weight
                a = 1.0 - total / float(count)
            else:
                if wp.static(perspective):
                    screen_r = cam.radius * cam.fx / p[2]
                else:
                    screen_r = cam.radius / cam.pixel
                for i in range(count):
                    k = offsets[i]
                    dx = (k[0] * rot[0] - k[1] * rot[1]) * screen_r
                    dy = (k[1] * rot[0] + k[0] * rot[1]) * screen_r
                    u = cxp + dx
                    v = cyp + dy
                    d = (position(u, v, bilinear(depth, u, v), cam) - p) * cam.inv_r
                    total += sao_term(wp.dot(d, d), wp.dot(d, n), cam.bias_r)
                a = sao_finish(total, cam)
            out[y, x] = a

        return ssao

    return _variant(("ssao_plain", method, perspective, masked, wrap), build)


def pad_kernel(wrap: bool) -> Any:
    """Copy a plane into a larger one with an apron of ``edge``-addressed texels."""

    def build() -> Any:
        address = _address(wrap)

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def pad(src: wp.array2d(dtype=float), apron: int, dst: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = src.shape[0]
            w = src.shape[1]
            dst[y, x] = src[address(y - apron, h), address(x - apron, w)]

        return pad

    return _variant(("pad", wrap), build)


def ssao_tiled_kernel(method: str, masked: bool, apron: int) -> Any:
    """Orthographic SSAO over shared-memory tiles (launch with ``wp.launch_tiled``).

    Each block loads its TILE_H × TILE_W pixels' depth plus an ``apron`` from an already
    padded depth (so the edge addressing is done once, by :func:`pad_kernel`), then every
    sample reads its four bilinear texels from shared memory. Valid while the screen radius
    R/pixel + 1 stays inside the apron; the launcher picks the apron.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron

        @wp.kernel(module="unique", module_options=_OPTIONS)
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                storage="shared", bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            inv_px = 1.0 / cam.pixel
            for pix in range(lane, TILE_H * TILE_W, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = by * TILE_H + ly
                x = bx * TILE_W + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = wp.tile_extract(tile, ly + apron, lx + apron)
                # tile coordinates of this pixel's centre, minus the bilinear half-texel
                bu = float(lx + apron)
                bv = float(ly + apron)
                total = float(0.0)
                if wp.static(hemisphere):
                    t = frame_tangent(n, rot[0], rot[1])
                    b = wp.cross(n, t)
                    su = wp.vec3(t[0], b[0], n[0]) * (cam.radius * inv_px)
                    sv = wp.vec3(t[1], b[1], n[1]) * (cam.radius * inv_px)
                    sw = wp.vec3(t[2], b[2], n[2]) * cam.radius
                    zb = pz - cam.bias
                    for i in range(count):
                        k = offsets[i]
                        kk = wp.vec3(k[0], k[1], k[2])
                        u = bu + wp.dot(su, kk)
                        v = bv + wp.dot(sv, kk)
                        limit = zb + wp.dot(sw, kk)
                        x0 = wp.floor(u)
                        y0 = wp.floor(v)
                        wx = u - x0
                        wy = v - y0
                        xi = int(x0)
                        yi = int(y0)
                        z00 = wp.tile_extract(tile, yi, xi)
                        z01 = wp.tile_extract(tile, yi, xi + 1)
                        z10 = wp.tile_extract(tile, yi + 1, xi)
                        z11 = wp.tile_extract(tile, yi + 1, xi + 1)
                        top = z00 + (z01 - z00) * wx
                        zs = top + (z10 + (z11 - z10) * wx - top) * wy
                        if zs <= limit:
                            dz = wp.abs(pz - zs)
                            weight = float(1.0)
                            if dz > cam.radius:
                                weight = smoothstep01(cam.radius / dz)
                            total += weight
                    a = 1.0 - total / float(count)
                else:
                    rs = cam.radius * inv_px
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    sv = cam.pixel * cam.inv_r
                    for i in range(count):
                        k = offsets[i]
                        dx = k[0] * rc - k[1] * rn
                        dy = k[1] * rc + k[0] * rn
                        u = bu + dx
                        v = bv + dy
                        x0 = wp.floor(u)
                        y0 = wp.floor(v)
                        wx = u - x0
                        wy = v - y0
                        xi = int(x0)
                        yi = int(y0)
                        z00 = wp.tile_extract(tile, yi, xi)
                        z01 = wp.tile_extract(tile, yi, xi + 1)
                        z10 = wp.tile_extract(tile, yi + 1, xi)
                        z11 = wp.tile_extract(tile, yi + 1, xi + 1)
                        top = z00 + (z01 - z00) * wx
                        zq = top + (z10 + (z11 - z10) * wx - top) * wy
                        vx = dx * sv
                        vy = dy * sv
                        vz = (zq - pz) * cam.inv_r
                        vv = vx * vx + vy * vy + vz * vz
                        vn = vx * n[0] + vy * n[1] + vz * n[2]
                        total += sao_term(vv, vn, cam.bias_r)
                    a = sao_finish(total, cam)
                out[y, x] = a

        return ssao

    return _variant(("ssao_tiled", method, masked, apron), build)


#: Samples the fast tiled SSAO keeps in shared memory (a larger N uses the other kernels).
SAMPLE_TILE = 256
#: 1.5·2^23: x + MAGIC − MAGIC rounds x to an integer in two exact float additions.
MAGIC = wp.constant(12582912.0)


@wp.func
def floor_small(x: float) -> float:
    """floor(x + 0.5) for |x| < 2^22 (ties to even): two float adds, no conversion unit.

    Bilinear interpolation is continuous, so where a tie picks the other texel pair the
    interpolated value is the same.
    """
    return (x + MAGIC) - MAGIC


def ssao_fast_kernel(method: str, masked: bool, apron: int, fast_math: bool) -> Any:
    """Orthographic SSAO over shared-memory tiles, tuned for throughput.

    Same contract as :func:`ssao_tiled_kernel`, and also: the sample table sits in shared
    memory; the texel pair is found with float rounding (:func:`floor_small`) and one
    float→int conversion per sample instead of four; the tile rows are padded to an odd
    stride (fewer bank conflicts); per-pixel constants are folded so that each sample
    costs three FMAs per coordinate; ``fast_math`` (CUDA only) makes the divisions
    approximate.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron + 1
        ftw = float(tw)
        tsize = th * tw

        @wp.kernel(module="unique", module_options={**_OPTIONS, "fast_math": fast_math})
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile2 = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                 storage="shared", bounds_check=False)
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                 storage="shared", bounds_check=True)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            inv_px = 1.0 / cam.pixel
            radius = cam.radius
            for pix in range(lane, TILE_H * TILE_W, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = by * TILE_H + ly
                x = bx * TILE_W + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = wp.tile_extract(tile, (ly + apron) * tw + lx + apron)
                # SPEC's x' = u − 0.5 in tile coordinates, minus another 0.5 for floor_small
                bu = float(lx + apron) - 0.5
                bv = float(ly + apron) - 0.5
                total = float(0.0)
                if wp.static(hemisphere):
                    t = frame_tangent(n, rot[0], rot[1])
                    b = wp.cross(n, t)
                    s = radius * inv_px
                    su0 = t[0] * s
                    su1 = b[0] * s
                    su2 = n[0] * s
                    sv0 = t[1] * s
                    sv1 = b[1] * s
                    sv2 = n[1] * s
                    sw0 = t[2] * radius
                    sw1 = b[2] * radius
                    sw2 = n[2] * radius
                    zb = pz - cam.bias
                    for i in range(count):
                        k = wp.tile_extract(table, i)
                        um = ((bu + su0 * k[0]) + su1 * k[1]) + su2 * k[2]
                        vm = ((bv + sv0 * k[0]) + sv1 * k[1]) + sv2 * k[2]
                        limit = ((zb + sw0 * k[0]) + sw1 * k[1]) + sw2 * k[2]
                        x0 = floor_small(um)
                        y0 = floor_small(vm)
                        wx = (um - x0) + 0.5
                        wy = (vm - y0) + 0.5
                        j = int(y0 * ftw + x0)
                        z00 = wp.tile_extract(tile, j)
                        z01 = wp.tile_extract(tile, j + 1)
                        z10 = wp.tile_extract(tile, j + tw)
                        z11 = wp.tile_extract(tile, j + tw + 1)
                        top = z00 + (z01 - z00) * wx
                        zs = top + ((z10 + (z11 - z10) * wx) - top) * wy
                        if zs <= limit:
                            dz = wp.abs(pz - zs)
                            weight = float(1.0)
                            if dz > radius:
                                weight = smoothstep01(radius / dz)
                            total += weight
                    a = 1.0 - total / float(count)
                else:
                    rs = radius * inv_px
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    # with v/R: v·n's screen part is k0·A + k1·B; |v_xy|² is α²·(R_s·px/R)²
                    sv = cam.pixel * cam.inv_r
                    coef_a = sv * (rc * n[0] + rn * n[1])
                    coef_b = sv * (rc * n[1] - rn * n[0])
                    rpx2 = (rs * sv) * (rs * sv)
                    nz = n[2]
                    inv_r = cam.inv_r
                    bias_r = cam.bias_r
                    for i in range(count):
                        k = wp.tile_extract(table, i)
                        um = (bu + k[0] * rc) - k[1] * rn
                        vm = (bv + k[1] * rc) + k[0] * rn
                        x0 = floor_small(um)
                        y0 = floor_small(vm)
                        wx = (um - x0) + 0.5
                        wy = (vm - y0) + 0.5
                        j = int(y0 * ftw + x0)
                        z00 = wp.tile_extract(tile, j)
                        z01 = wp.tile_extract(tile, j + 1)
                        z10 = wp.tile_extract(tile, j + tw)
                        z11 = wp.tile_extract(tile, j + tw + 1)
                        top = z00 + (z01 - z00) * wx
                        vz = ((top + ((z10 + (z11 - z10) * wx) - top) * wy) - pz) * inv_r
                        vv = vz * vz + k[3] * rpx2
                        vn = (vz * nz + k[0] * coef_a) + k[1] * coef_b
                        total += sao_term(vv, vn, bias_r)
                    a = sao_finish(total, cam)
                out[y, x] = a

        return ssao

    return _variant(("ssao_fast", method, masked, apron, fast_math), build)


# -- v3: class-deinterleaved SAO and two-pixel hemisphere -----------------------------------

#: Side (pixels) of the block region of :func:`ssao_classes_kernel`: 16 classes × 8 × 8 pixels.
CLASS_TILE = 32
#: Most samples (rounded up to a multiple of 4) the classes kernel keeps in shared memory.
CLASS_SAMPLES = 128
#: Blocks per SM the classes kernel is compiled for (``__launch_bounds__``: caps registers,
#: which the unrolled two-pixel loop would otherwise push past 160).
CLASS_BLOCKS = 3


def class_layout(apron: int) -> tuple[int, int, int]:
    """(rows, phase width S, row stride L) of the classes kernel's deinterleaved depth tile.

    Row Y of the tile holds its texels X in phase order: texel X sits at column
    (X mod 4)·S + X div 4, so the lanes of a warp (one rotation class, pixels 4 apart)
    read consecutive words. L = 4S + 2 (≡ 2 mod 4) spreads the warp's four pixel rows over
    distinct banks.
    """
    rows = CLASS_TILE + 2 * apron
    phase = (CLASS_TILE + 2 * apron + 3) // 4
    return rows, phase, 4 * phase + 2


def class_tile_bytes(apron: int, samples: int) -> int:
    """Shared memory of :func:`ssao_classes_kernel` (depth tile, column map, tables), bytes."""
    rows, _, stride = class_layout(apron)
    padded = -(-samples // 4) * 4
    return rows * stride * 4 + stride * 4 + 16 * padded * 40


def class_columns(apron: int) -> np.ndarray:
    """Source column (relative to the block's origin) of each column of the tile."""
    _, phase, stride = class_layout(apron)
    c = np.arange(stride)
    cols = 4 * (c % phase) + c // phase
    cols[c >= 4 * phase] = 0  # the two stride-padding columns (never read)
    return cols.astype(np.int32)


def class_tables(offsets: np.ndarray, rotation: np.ndarray, radius: float, pixel: float,
                 apron: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-(class, sample) constants of the orthographic SAO, float64 math, float32 out.

    ``offsets`` (N, ≥2): the unrotated spiral; ``rotation`` (4, 4, 2). Class c = 4·(y mod 4)
    + x mod 4. Returns, each of 16·NP rows (NP = N rounded up to a multiple of 4):
    bilinear weights over R (w00, w01, w10, w11)/R; (v_x/R, v_y/R, 1 − |v_xy/R|²,
    |v_xy/R|² + 0.01); the tile offsets (c00, c01) of the texels (x0, y0), (x0 + 1, y0)
    relative to the lane's base (rows y0 + 1 are one row stride further). Padding samples
    have 1 − |v_xy|² = −1, so they never contribute.
    """
    _, phase, stride = class_layout(apron)
    count = offsets.shape[0]
    padded = -(-count // 4) * 4
    weights = np.zeros((16, padded, 4))
    screen = np.zeros((16, padded, 4))
    screen[:, :, 2] = -1.0
    screen[:, :, 3] = 1.01
    index = np.zeros((16, padded, 2), dtype=np.int64)
    rs = radius / pixel
    with np.errstate(over="ignore", divide="ignore"):
        inv_r = 1.0 / radius
    a0 = offsets[:, 0].astype(np.float64)
    a1 = offsets[:, 1].astype(np.float64)
    for cls in range(16):
        cy, cx = divmod(cls, 4)
        cos, sin = (float(v) for v in rotation[cy, cx])
        dx = (a0 * cos - a1 * sin) * rs
        dy = (a1 * cos + a0 * sin) * rs
        di = np.floor(dx)
        dj = np.floor(dy)
        wx = dx - di
        wy = dy - dj
        weights[cls, :count] = np.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy,
                                         wx * wy], axis=1) * inv_r
        vx = dx * pixel * inv_r
        vy = dy * pixel * inv_r
        vxy = vx * vx + vy * vy
        screen[cls, :count] = np.stack([vx, vy, 1.0 - vxy, vxy + 0.01], axis=1)
        x0 = (cx + apron + di).astype(np.int64)
        y0 = (cy + apron + dj).astype(np.int64)
        index[cls, :count, 0] = y0 * stride + (x0 % 4) * phase + x0 // 4
        index[cls, :count, 1] = y0 * stride + ((x0 + 1) % 4) * phase + (x0 + 1) // 4
        index[cls, count:] = index[cls, 0]
    # w/R overflows float32 for R < ~1e-38: such samples give v_z = ±inf or NaN, and the
    # kernel's max(·, 0) factors make them contribute 0 (A = 1, as the reference)
    with np.errstate(over="ignore"):
        w32 = weights.reshape(-1, 4).astype(np.float32)
        s32 = screen.reshape(-1, 4).astype(np.float32)
    return w32, s32, index.reshape(-1, 2).astype(np.int32)


def ssao_classes_kernel(masked: bool, apron: int, samples: int, fast_math: bool,
                        threads: int = TILE_THREADS, min_blocks: int = CLASS_BLOCKS,
                        unroll: int = 4) -> Any:
    """Orthographic SAO, deinterleaved by rotation class (launch with ``wp.launch_tiled``).

    For an orthographic camera the SAO tap of sample k is the same screen offset for every
    pixel of a rotation class (x mod 4, y mod 4), so its texel offsets, bilinear weights and
    v_xy come from a per-(class, sample) table made on the host (:func:`class_tables`).
    A block covers CLASS_TILE² pixels; each warp takes one class at a time, lane (i, j)
    (i < 8, j < 4) the pixels (4i + cx, 4j + cy) and (4i + cx, 4j + cy + 16), so the table
    entry is one broadcast for the warp and shared by both pixels. The depth tile is loaded
    deinterleaved (:func:`class_layout`) from the padded depth, so the warp's loads are free
    of bank conflicts. ``samples`` is N rounded up to a multiple of 4; the sample loop is
    unrolled by ``unroll`` (1, 2 or 4), and the kernel is compiled for blocks of
    ``threads`` threads (a divisor of 512), ``min_blocks`` of them per SM.
    """

    def build() -> Any:
        rows, phase, stride = class_layout(apron)
        tsize = rows * stride
        entries = 16 * samples
        half = 16 * stride  # tile offset of the second pixel (16 rows down)

        @wp.func
        def accumulate(total: float, tile: wp.tile(dtype=float, shape=(tsize,)), ja: int,
                       jb: int, wgt: wp.vec4, scr: wp.vec4, pzr: float, n: wp.vec3,
                       bias_r: float) -> float:
            """total + one SAO sample, without a branch.

            max(1 − |v/R|², 0)³ · max((v/R)·n − β/R, 0) / (|v/R|² + 0.01): outside the
            radius the first factor is 0 and the second finite or NaN, which max turns to 0.
            """
            vz = (((wp.tile_extract(tile, ja) * wgt[0] - pzr)
                   + wp.tile_extract(tile, jb) * wgt[1])
                  + wp.tile_extract(tile, ja + stride) * wgt[2]) \
                + wp.tile_extract(tile, jb + stride) * wgt[3]
            vz2 = vz * vz
            fall = wp.max(scr[2] - vz2, 0.0)
            num = ((vz * n[2] - bias_r) + scr[0] * n[0]) + scr[1] * n[1]
            term = wp.max(num / (vz2 + scr[3]), 0.0)
            return total + (fall * fall) * (fall * term)

        @wp.kernel(module="unique", module_options={**_OPTIONS, "fast_math": fast_math},
                   launch_bounds=(threads, min_blocks))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), columns: wp.array(dtype=int),
                 weights: wp.array(dtype=wp.vec4), screen: wp.array(dtype=wp.vec4),
                 index: wp.array(dtype=wp.vec2i), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            cols = wp.tile_load(columns, shape=(stride,), offset=(0,), storage="shared",
                                bounds_check=False)
            tile2 = wp.tile_load_indexed(padded, indices=cols, shape=(rows, stride),
                                         offset=(by * CLASS_TILE, bx * CLASS_TILE), axis=1,
                                         storage="shared")
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            wt = wp.tile_load(weights, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            st = wp.tile_load(screen, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            it = wp.tile_load(index, shape=(entries,), offset=(0,), storage="shared",
                              bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
            bias_r = cam.bias_r
            inv_r = cam.inv_r
            # work item = (class, lane of a 32-wide warp); any block size covers all 512
            for item in range(lane, 16 * 32, wp.block_dim()):
                cls = item // 32
                q = item - 32 * cls
                i = q % 8
                j = q // 8
                base = 4 * j * stride + i
                cy = cls // 4
                cx = cls - 4 * cy
                x = bx * CLASS_TILE + 4 * i + cx
                ya = by * CLASS_TILE + 4 * j + cy
                yb = ya + 16
                live_a = x < w and ya < h
                live_b = x < w and yb < h
                if wp.static(masked):
                    if live_a:
                        if mask[ya, x] != wp.uint8(0):
                            out[ya, x] = 1.0
                            live_a = False
                    if live_b:
                        if mask[yb, x] != wp.uint8(0):
                            out[yb, x] = 1.0
                            live_b = False
                if not (live_a or live_b):
                    continue
                xc = wp.min(x, w - 1)
                yac = wp.min(ya, h - 1)
                ybc = wp.min(yb, h - 1)
                na = wp.vec3(normals[yac, xc, 0], normals[yac, xc, 1], normals[yac, xc, 2])
                nb = wp.vec3(normals[ybc, xc, 0], normals[ybc, xc, 1], normals[ybc, xc, 2])
                xt = cx + apron
                centre = base + (cy + apron) * stride + (xt % 4) * phase + xt // 4
                pza = wp.tile_extract(tile, centre) * inv_r
                pzb = wp.tile_extract(tile, centre + half) * inv_r
                ta = float(0.0)
                tb = float(0.0)
                row = cls * samples
                # a runtime trip count: a constant one would be unrolled whole by the compiler
                for k4 in range(weights.shape[0] // (16 * unroll)):
                    for u in range(unroll):
                        e = row + unroll * k4 + u
                        wgt = wp.tile_extract(wt, e)
                        scr = wp.tile_extract(st, e)
                        off = wp.tile_extract(it, e)
                        ja = base + off[0]
                        jb = base + off[1]
                        ta = accumulate(ta, tile, ja, jb, wgt, scr, pza, na, bias_r)
                        tb = accumulate(tb, tile, ja + half, jb + half, wgt, scr, pzb, nb,
                                        bias_r)
                if live_a:
                    out[ya, x] = sao_finish(ta, cam)
                if live_b:
                    out[yb, x] = sao_finish(tb, cam)

        return ssao

    return _variant(("ssao_classes", masked, apron, samples, fast_math, threads, min_blocks,
                     unroll), build)


@wp.struct
class HemiPixel:
    """Per-pixel constants of the fast hemisphere loop: the frame scaled to tile units."""

    su: wp.vec3
    sv: wp.vec3
    sw: wp.vec3
    bu: float
    bv: float
    zb: float
    pz: float


@wp.func
def hemi_pixel(n: wp.vec3, rot: wp.vec2, pz: float, lx: int, ly: int, apron: int,
               cam: Cam) -> HemiPixel:
    """The frame T, B, N of a pixel folded into the tile-coordinate FMAs of its samples."""
    t = frame_tangent(n, rot[0], rot[1])
    b = wp.cross(n, t)
    s = cam.radius / cam.pixel
    hp = HemiPixel()
    hp.su = wp.vec3(t[0], b[0], n[0]) * s
    hp.sv = wp.vec3(t[1], b[1], n[1]) * s
    hp.sw = wp.vec3(t[2], b[2], n[2]) * cam.radius
    # SPEC's x' = u − 0.5 in tile coordinates
    hp.bu = float(lx + apron)
    hp.bv = float(ly + apron)
    hp.zb = pz - cam.bias
    hp.pz = pz
    return hp


def ssao_fast2_kernel(masked: bool, apron: int, fast_math: bool) -> Any:
    """The fast tiled hemisphere SSAO with two pixels a thread (launch with ``wp.launch_tiled``).

    Same tiles, padding and results as :func:`ssao_fast_kernel`; each thread evaluates the
    pixels (x, y) and (x, y + TILE_H/2) in one sample loop unrolled by 2, so each sample-table
    read and the loop overhead serve four samples, and the two pixels' dependent chains
    (shared load → bilinear → compare) overlap.
    """

    def build() -> Any:
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron + 1
        ftw = float(tw)
        tsize = th * tw
        pair = TILE_H * TILE_W // 2

        @wp.func
        def sample(tile: wp.tile(dtype=float, shape=(tsize,)), k: wp.vec4, hp: HemiPixel,
                   radius: float) -> float:
            kk = wp.vec3(k[0], k[1], k[2])
            um = ((hp.bu + hp.su[0] * kk[0]) + hp.su[1] * kk[1]) + hp.su[2] * kk[2]
            vm = ((hp.bv + hp.sv[0] * kk[0]) + hp.sv[1] * kk[1]) + hp.sv[2] * kk[2]
            limit = ((hp.zb + hp.sw[0] * kk[0]) + hp.sw[1] * kk[1]) + hp.sw[2] * kk[2]
            # floor on the conversion unit (one instruction) rather than floor_small's
            # four adds: with two pixels a thread the issue slots are the scarcer resource
            x0 = wp.floor(um)
            y0 = wp.floor(vm)
            wx = um - x0
            wy = vm - y0
            j = int(y0 * ftw + x0)
            z00 = wp.tile_extract(tile, j)
            z01 = wp.tile_extract(tile, j + 1)
            z10 = wp.tile_extract(tile, j + tw)
            z11 = wp.tile_extract(tile, j + tw + 1)
            top = z00 + (z01 - z00) * wx
            zs = top + ((z10 + (z11 - z10) * wx) - top) * wy
            weight = float(0.0)
            if zs <= limit:
                weight = 1.0
                dz = wp.abs(hp.pz - zs)
                if dz > radius:
                    weight = smoothstep01(radius / dz)
            return weight

        @wp.kernel(module="unique", module_options={**_OPTIONS, "fast_math": fast_math})
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile2 = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                 storage="shared", bounds_check=False)
            tile = wp.tile_reshape(tile2, shape=(tsize,))
            table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                 storage="shared", bounds_check=True)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            radius = cam.radius
            for pix in range(lane, pair, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                lyb = ly + TILE_H // 2
                x = bx * TILE_W + lx
                ya = by * TILE_H + ly
                yb = by * TILE_H + lyb
                live_a = x < w and ya < h
                live_b = x < w and yb < h
                if wp.static(masked):
                    if live_a:
                        if mask[ya, x] != wp.uint8(0):
                            out[ya, x] = 1.0
                            live_a = False
                    if live_b:
                        if mask[yb, x] != wp.uint8(0):
                            out[yb, x] = 1.0
                            live_b = False
                if not (live_a or live_b):
                    continue
                xc = wp.min(x, w - 1)
                yac = wp.min(ya, h - 1)
                ybc = wp.min(yb, h - 1)
                na = wp.vec3(normals[yac, xc, 0], normals[yac, xc, 1], normals[yac, xc, 2])
                nb = wp.vec3(normals[ybc, xc, 0], normals[ybc, xc, 1], normals[ybc, xc, 2])
                rot = rotation[(ya % 4) * 4 + x % 4]  # yb ≡ ya (mod 4)
                pza = wp.tile_extract(tile, (ly + apron) * tw + lx + apron)
                pzb = wp.tile_extract(tile, (lyb + apron) * tw + lx + apron)
                hpa = hemi_pixel(na, rot, pza, lx, ly, apron, cam)
                hpb = hemi_pixel(nb, rot, pzb, lx, lyb, apron, cam)
                ta = float(0.0)
                tb = float(0.0)
                pairs = count // 2
                for i2 in range(pairs):
                    for u in range(2):
                        k = wp.tile_extract(table, 2 * i2 + u)
                        ta += sample(tile, k, hpa, radius)
                        tb += sample(tile, k, hpb, radius)
                if count - 2 * pairs == 1:
                    k = wp.tile_extract(table, count - 1)
                    ta += sample(tile, k, hpa, radius)
                    tb += sample(tile, k, hpb, radius)
                if live_a:
                    out[ya, x] = 1.0 - ta / float(count)
                if live_b:
                    out[yb, x] = 1.0 - tb / float(count)

        return ssao

    return _variant(("ssao_fast2", masked, apron, fast_math), build)


# -- v4: centred bilinear terms in shared memory ---------------------------------------------


@wp.func
def quad_terms(z00: float, z01: float, z10: float, z11: float) -> wp.vec4:
    """Bilinear blend of a texel quad as P + Dx·wx + Dy·wy + Dxy·wx·wy, wx, wy ∈ [−½, ½]
    measured from the quad's centre: (P, Dx, Dy, Dxy)."""
    top = z00 + z01
    bottom = z10 + z11
    return wp.vec4(0.25 * (top + bottom), 0.5 * ((z01 - z00) + (z11 - z10)),
                   0.5 * (bottom - top), (z11 - z10) - (z01 - z00))


@wp.func
def hemi_tap_point(hp: HemiPixel, kx: float, ky: float, kz: float) -> wp.vec3:
    """A hemisphere tap's tile coordinates (less ½) and its occlusion limit S_z − bias."""
    return wp.vec3(((hp.bu + hp.su[0] * kx) + hp.su[1] * ky) + hp.su[2] * kz,
                   ((hp.bv + hp.sv[0] * kx) + hp.sv[1] * ky) + hp.sv[2] * kz,
                   ((hp.zb + hp.sw[0] * kx) + hp.sw[1] * ky) + hp.sw[2] * kz)


@wp.func
def quad_blend(q: wp.vec4, wx: float, wy: float) -> float:
    """The bilinear value of quad terms (P, Dx, Dy, Dxy) at offsets wx, wy from the centre."""
    return (q[0] + q[2] * wy) + wx * (q[1] + q[3] * wy)


@wp.func
def sao_tap_term(zs: float, k0: float, k1: float, k3: float, pzr: float, inv_r: float,
                 coef_a: float, coef_b: float, nz: float, bias_r: float) -> float:
    """One SAO tap of the tiled kernels from its depth zs, in the v/R form (0 outside R)."""
    vz = zs * inv_r - pzr
    vv = vz * vz + k3
    num = ((k0 * coef_a - bias_r) + k1 * coef_b) + vz * nz
    # outside R the first factor is 0 (and the second finite or NaN: max makes it 0)
    fall = wp.max(1.0 - vv, 0.0)
    return (fall * fall) * (fall * wp.max(num / (vv + 0.01), 0.0))


#: Blocks per SM the quad kernel is compiled for (caps its registers at 64).
QUAD_BLOCKS = 4


def quad_layout(apron: int) -> tuple[int, int, int]:
    """(rows, row stride, padded size) of the quad tile of :func:`ssao_quad_kernel`.

    Quad (r, c) reads padded texels r..r+1, c..c+1 of the block's region; the last row of
    quads would read one row past the padded depth (whose extra column covers the last
    column), and no tap reaches it (the apron is the taps' reach + 2), so it is left out.
    """
    rows = TILE_H + 2 * apron - 1
    stride = TILE_W + 2 * apron
    size = -(-rows * stride // TILE_THREADS) * TILE_THREADS
    return rows, stride, size


def quad_tile_bytes(apron: int) -> int:
    """Shared memory of :func:`ssao_quad_kernel` (quad tile and sample table), bytes."""
    return quad_layout(apron)[2] * 16 + SAMPLE_TILE * 16


def ssao_quad_kernel(method: str, masked: bool, apron: int, fast_math: bool,
                     floor: int = 0) -> Any:
    """Orthographic SSAO over a tile of bilinear terms (launch with ``wp.launch_tiled``).

    Same contract, padded depth and block shape as :func:`ssao_fast_kernel`. The block
    first turns its depth tile into one (P, Dx, Dy, Dxy) entry per texel quad
    (:func:`quad_terms`), so that a sample reads one 16-byte word instead of four texels and
    blends with three FMAs: zs = (P + Dy·wy) + wx·(Dx + Dxy·wy), with wx, wy ∈ [−½, ½] the
    offsets from the quad's centre, which float rounding (:func:`floor_small`) gives in one
    add each. Hemisphere: when the block's depth range is within R no sample can be
    down-weighted, and the block runs a loop without the range weight. The block size must
    divide TILE_THREADS.

    ``floor`` builds a benchmark's floor, not SSAO: 1 or 2 leave the tile zero (no fill from
    the depth, no range reduction) and run the loop without (1) or with (2) the range
    weight, so that their time is that of the taps and the per-pixel setup alone.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        rows, stride, size = quad_layout(apron)
        fstride = float(stride)
        live = rows * stride

        @wp.func
        def hemi_sample(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k: wp.vec4,
                        hp: HemiPixel, radius: float, weighted: bool) -> float:
            tap = hemi_tap_point(hp, k[0], k[1], k[2])
            um = tap[0]
            vm = tap[1]
            limit = tap[2]
            x0 = floor_small(um)
            y0 = floor_small(vm)
            q = wp.tile_extract(quad, int(y0 * fstride + x0))
            zs = quad_blend(q, um - x0, vm - y0)
            weight = float(1.0)
            if weighted:
                # R/max(|Δz|, R) is 1 within R, so one smoothstep covers both cases
                t = radius / wp.max(wp.abs(hp.pz - zs), radius)
                weight = t * t * (3.0 - 2.0 * t)
            return wp.where(zs <= limit, weight, 0.0)

        @wp.func
        def sao_sample(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k: wp.vec4, bu: float,
                       bv: float, rc: float, rn: float, pzr: float, inv_r: float,
                       coef_a: float, coef_b: float, nz: float, bias_r: float) -> float:
            um = (bu + k[0] * rc) - k[1] * rn
            vm = (bv + k[1] * rc) + k[0] * rn
            x0 = floor_small(um)
            y0 = floor_small(vm)
            wx = um - x0
            wy = vm - y0
            q = wp.tile_extract(quad, int(y0 * fstride + x0))
            return sao_tap_term(quad_blend(q, wx, wy), k[0], k[1], k[3], pzr, inv_r, coef_a,
                                coef_b, nz, bias_r)

        @wp.kernel(module="unique", module_options={**_OPTIONS, "fast_math": fast_math},
                   launch_bounds=(TILE_THREADS, QUAD_BLOCKS))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            oy = by * TILE_H
            ox = bx * TILE_W
            quad = wp.tile_zeros(shape=(size,), dtype=wp.vec4, storage="shared")
            threads = wp.block_dim()
            lo = float(3.0e38)
            hi = float(-3.0e38)
            fills = size // threads
            if wp.static(floor != 0):
                fills = 0
            for f in range(fills):
                e = f * threads + lane
                terms = wp.vec4(0.0)
                if e < live:
                    r = e // stride
                    c = e - r * stride
                    z00 = padded[oy + r, ox + c]
                    z01 = padded[oy + r, ox + c + 1]
                    z10 = padded[oy + r + 1, ox + c]
                    z11 = padded[oy + r + 1, ox + c + 1]
                    terms = quad_terms(z00, z01, z10, z11)
                    lo = wp.min(lo, wp.min(wp.min(z00, z01), wp.min(z10, z11)))
                    hi = wp.max(hi, wp.max(wp.max(z00, z01), wp.max(z10, z11)))
                quad[e] = terms  # every thread assigns (the assignment synchronises)
            table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                 storage="shared", bounds_check=True)
            weighted = wp.static(floor != 1)
            if wp.static(hemisphere and floor == 0):
                low = wp.tile_extract(wp.tile_min(wp.tile(lo)), 0)
                high = wp.tile_extract(wp.tile_max(wp.tile(hi)), 0)
                weighted = not (high - low <= cam.radius)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            radius = cam.radius
            inv_r = cam.inv_r
            bias_r = cam.bias_r
            for pix in range(lane, TILE_H * TILE_W, threads):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = oy + ly
                x = ox + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = padded[y + apron, x + apron]
                total = float(0.0)
                if wp.static(hemisphere):
                    # tile coordinates of SPEC's x' = u − 0.5, less ½ more for floor_small
                    hp = hemi_pixel(n, rot, pz, lx, ly, apron, cam)
                    hp.bu = hp.bu - 0.5
                    hp.bv = hp.bv - 0.5
                    if weighted:
                        for i in range(count):
                            total += hemi_sample(quad, wp.tile_extract(table, i), hp, radius,
                                                 True)
                    else:
                        for i in range(count):
                            total += hemi_sample(quad, wp.tile_extract(table, i), hp, radius,
                                                 False)
                    out[y, x] = 1.0 - total / float(count)
                else:
                    rs = radius / cam.pixel
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    sv = cam.pixel * inv_r
                    coef_a = sv * (rc * n[0] + rn * n[1])
                    coef_b = sv * (rc * n[1] - rn * n[0])
                    bu = float(lx + apron) - 0.5
                    bv = float(ly + apron) - 0.5
                    pzr = pz * inv_r
                    for i in range(count):
                        total += sao_sample(quad, wp.tile_extract(table, i), bu, bv, rc, rn,
                                            pzr, inv_r, coef_a, coef_b, n[2], bias_r)
                    out[y, x] = sao_finish(total, cam)

        return ssao

    return _variant(("ssao_quad", method, masked, apron, fast_math)
                    + ((floor,) if floor else ()), build)


# -- v7: one rotation class a warp, the sample table in constant memory ---------------------

#: Largest N whose sample table :func:`ssao_quadclass_kernel` takes as a launch argument
#: (constant memory, 16 bytes a sample, its loop unrolled); a larger N reads the table from
#: shared memory.
PARAM_SAMPLES = 128
#: The same on the CPU, where clang takes minutes to compile 64 unrolled taps.
PARAM_SAMPLES_CPU = 16
#: Bits of :data:`MAGIC` as int32: the bits of x + MAGIC less these are round(x), |x| < 2^22.
MAGIC_BITS = wp.constant(0x4B400000)
SampleVector = wp.types.vector(length=4 * PARAM_SAMPLES, dtype=float)


@wp.struct
class SampleParams:
    """A sample table as a launch argument: sample i's (x, y, z, w) at 4i .. 4i + 3."""

    k: SampleVector


def sample_params(offsets: np.ndarray) -> SampleParams:
    """The (N, 4) float32 sample table (N <= PARAM_SAMPLES) as a :class:`SampleParams`."""
    table = np.zeros(4 * PARAM_SAMPLES, dtype=np.float32)
    table[:offsets.size] = np.asarray(offsets, dtype=np.float32).ravel()
    params = SampleParams()
    params.k = SampleVector(*(float(v) for v in table))
    return params


def quadclass_layout(apron: int) -> tuple[int, int, int, int]:
    """(rows, width, quarter, size) of the quad tile of :func:`ssao_quadclass_kernel`.

    The tile holds the same quads as :func:`quad_layout`'s, ``rows`` × ``width``, with quad
    (r, c) at entry r·4q + (c mod 4)·q + c div 4 (q = ``quarter``, ⌈width/4⌉ rounded up to a
    multiple of 8): the columns of each residue mod 4 side by side, so that taps of pixels
    4 apart in x at the same offset fall in 8 different bank groups. ``size`` adds one entry
    a thread for the fill's spare assignments.
    """
    rows = TILE_H + 2 * apron - 1
    width = TILE_W + 2 * apron
    quarter = -(-width // 32) * 8
    return rows, width, quarter, rows * 4 * quarter + TILE_THREADS


def quadclass_tile_bytes(apron: int, table_in_shared: bool) -> int:
    """Shared memory of :func:`ssao_quadclass_kernel`, bytes."""
    return quadclass_layout(apron)[3] * 16 + (SAMPLE_TILE * 16 if table_in_shared else 0)


def ssao_quadclass_kernel(method: str, masked: bool, apron: int, fast_math: bool,
                          count: int, blocks: int = QUAD_BLOCKS) -> Any:
    """Orthographic SSAO over the quad tile, one rotation class a warp (``wp.launch_tiled``,
    TILE_THREADS threads a block).

    Same contract, padded depth, quad terms and results as :func:`ssao_quad_kernel`. Warp w
    of a block evaluates the pixels of rotation classes w and w + 8: lane a + 8b takes pixel
    (c mod 4 + 4a, c div 4 + 4b) of the 32 × 16 block, so the 8 lanes of a quarter-warp are
    pixels 4 apart in one row, with one rotation. Their taps land at nearby offsets (the
    same offset in SAO, whose taps depend only on the class), which the tile's layout
    (:func:`quadclass_layout`) spreads over the banks. ``count`` > 0 (at most
    PARAM_SAMPLES) compiles the sample count in and reads the table from the ``table``
    launch argument, which lives in constant memory, with the sample loop unrolled;
    ``count`` = 0 reads ``offsets`` from shared memory in a loop. Tap coordinates become tile
    indices from the bits of the rounding's float sum (no conversion instructions).
    ``blocks``: blocks per SM the kernel is compiled for (it caps the registers).
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        rows, width, quarter, size = quadclass_layout(apron)
        row = 4 * quarter
        live = rows * width
        in_params = count > 0

        @wp.func
        def hemi_tap(quad: wp.tile(dtype=wp.vec4, shape=(size,)), kx: float, ky: float,
                     kz: float, hp: HemiPixel, radius2: float, weighted: bool) -> float:
            """4 × the occlusion weight of one tap (4 inside R: see the finish)."""
            tap = hemi_tap_point(hp, kx, ky, kz)
            um = tap[0]
            vm = tap[1]
            limit = tap[2]
            tu = um + MAGIC
            tv = vm + MAGIC
            ix = wp.cast(tu, int) - MAGIC_BITS
            iy = wp.cast(tv, int) - MAGIC_BITS
            wx = um - (tu - MAGIC)
            wy = vm - (tv - MAGIC)
            q = wp.tile_extract(quad, iy * row + (ix & 3) * quarter + (ix >> 2))
            zs = quad_blend(q, wx, wy)
            weight = float(4.0)
            if weighted:
                # u = 2R/max(|Δz|, R) = 2t: 4·smoothstep(t) = u²(3 − u), 4 within R
                u = radius2 / wp.max(wp.abs(hp.pz - zs), 0.5 * radius2)
                weight = (u * u) * (3.0 - u)
            return wp.where(zs <= limit, weight, 0.0)

        @wp.func
        def sao_tap(quad: wp.tile(dtype=wp.vec4, shape=(size,)), k0: float, k1: float,
                    k3: float, bu: float, bv: float, rc: float, rn: float, pzr: float,
                    inv_r: float, coef_a: float, coef_b: float, nz: float,
                    bias_r: float) -> float:
            um = (bu + k0 * rc) - k1 * rn
            vm = (bv + k1 * rc) + k0 * rn
            tu = um + MAGIC
            tv = vm + MAGIC
            ix = wp.cast(tu, int) - MAGIC_BITS
            iy = wp.cast(tv, int) - MAGIC_BITS
            wx = um - (tu - MAGIC)
            wy = vm - (tv - MAGIC)
            q = wp.tile_extract(quad, iy * row + (ix & 3) * quarter + (ix >> 2))
            return sao_tap_term(quad_blend(q, wx, wy), k0, k1, k3, pzr, inv_r, coef_a,
                                coef_b, nz, bias_r)

        options = {**_OPTIONS, "fast_math": fast_math, "max_unroll": max(count, 1)}

        @wp.kernel(module="unique", module_options=options,
                   launch_bounds=(TILE_THREADS, blocks))
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 table: SampleParams, rotation: wp.array(dtype=wp.vec2), cam: Cam,
                 out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            oy = by * TILE_H
            ox = bx * TILE_W
            quad = wp.tile_zeros(shape=(size,), dtype=wp.vec4, storage="shared")
            threads = wp.block_dim()
            lo = float(3.0e38)
            hi = float(-3.0e38)
            for f in range((live + threads - 1) // threads):
                e = f * threads + lane
                dest = size - TILE_THREADS + lane  # spare assignments land past the quads
                terms = wp.vec4(0.0)
                if e < live:
                    r = e // width
                    c = e - r * width
                    dest = r * row + (c & 3) * quarter + (c >> 2)
                    z00 = padded[oy + r, ox + c]
                    z01 = padded[oy + r, ox + c + 1]
                    z10 = padded[oy + r + 1, ox + c]
                    z11 = padded[oy + r + 1, ox + c + 1]
                    terms = quad_terms(z00, z01, z10, z11)
                    lo = wp.min(lo, wp.min(wp.min(z00, z01), wp.min(z10, z11)))
                    hi = wp.max(hi, wp.max(wp.max(z00, z01), wp.max(z10, z11)))
                quad[dest] = terms  # every thread assigns (the assignment synchronises)
            if wp.static(not in_params):
                shared_table = wp.tile_load(offsets, shape=(SAMPLE_TILE,), offset=(0,),
                                            storage="shared", bounds_check=True)
            weighted = True
            if wp.static(hemisphere):
                low = wp.tile_extract(wp.tile_min(wp.tile(lo)), 0)
                high = wp.tile_extract(wp.tile_max(wp.tile(hi)), 0)
                weighted = not (high - low <= cam.radius)
            h = out.shape[0]
            w = out.shape[1]
            runtime_count = offsets.shape[0]
            radius = cam.radius
            inv_r = cam.inv_r
            bias_r = cam.bias_r
            # pixel p = 256j + t of the block is thread t's j-th: warp t div 32 takes
            # classes (t div 32) + 8j (a loop at run time: unrolled, it would double the
            # unrolled sample loops; on the CPU one thread runs the block)
            for pix in range(lane, 2 * TILE_THREADS, threads):
                t = pix % TILE_THREADS
                c = t // 32 + 8 * (pix // TILE_THREADS)
                a = t % 8
                b = (t % 32) // 8
                lx = c % 4 + 4 * a
                ly = c // 4 + 4 * b
                y = oy + ly
                x = ox + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = padded[y + apron, x + apron]
                total = float(0.0)
                if wp.static(hemisphere):
                    hp = hemi_pixel(n, rot, pz, lx, ly, apron, cam)
                    hp.bu = hp.bu - 0.5
                    hp.bv = hp.bv - 0.5
                    radius2 = 2.0 * radius
                    if wp.static(in_params):
                        if weighted:
                            for i in range(count):
                                total += hemi_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                                  table.k[4 * i + 2], hp, radius2, True)
                        else:
                            for i in range(count):
                                total += hemi_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                                  table.k[4 * i + 2], hp, radius2, False)
                        out[y, x] = 1.0 - total * (0.25 / float(count))
                    else:
                        for i in range(runtime_count):
                            k = wp.tile_extract(shared_table, i)
                            total += hemi_tap(quad, k[0], k[1], k[2], hp, radius2, weighted)
                        out[y, x] = 1.0 - total * (0.25 / float(runtime_count))
                else:
                    rs = radius / cam.pixel
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    sv = cam.pixel * inv_r
                    coef_a = sv * (rc * n[0] + rn * n[1])
                    coef_b = sv * (rc * n[1] - rn * n[0])
                    bu = float(lx + apron) - 0.5
                    bv = float(ly + apron) - 0.5
                    pzr = pz * inv_r
                    if wp.static(in_params):
                        for i in range(count):
                            total += sao_tap(quad, table.k[4 * i], table.k[4 * i + 1],
                                             table.k[4 * i + 3], bu, bv, rc, rn, pzr, inv_r,
                                             coef_a, coef_b, n[2], bias_r)
                    else:
                        for i in range(runtime_count):
                            k = wp.tile_extract(shared_table, i)
                            total += sao_tap(quad, k[0], k[1], k[3], bu, bv, rc, rn, pzr,
                                             inv_r, coef_a, coef_b, n[2], bias_r)
                    out[y, x] = sao_finish(total, cam)

        return ssao

    return _variant(("ssao_quadclass", method, masked, apron, fast_math, count, blocks),
                    build)


def quad_plane_kernel() -> Any:
    """The (H + 1) × (W + 1) texel quads of a plane under clamp addressing: entry (r, c)
    holds texels (r − 1, c − 1), (r − 1, c), (r, c − 1), (r, c), clamped, so that every
    quad a clamped bilinear lookup can touch is one entry (launch over (H + 1, W + 1))."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def quads(plane: wp.array2d(dtype=float), out: wp.array2d(dtype=wp.vec4)):
            r, c = wp.tid()
            h = plane.shape[0]
            w = plane.shape[1]
            y0 = clamp_index(r - 1, h)
            y1 = clamp_index(r, h)
            x0 = clamp_index(c - 1, w)
            x1 = clamp_index(c, w)
            out[r, c] = wp.vec4(plane[y0, x0], plane[y0, x1], plane[y1, x0], plane[y1, x1])

        return quads

    return _variant(("quad_plane",), build)


#: Largest (H + 1)·(W + 1) of :func:`ssao_quad_perspective_kernel`: its quad index is float
#: arithmetic, exact below 2^24.
QUAD_PERSPECTIVE_LIMIT = 1 << 24


def ssao_quad_perspective_kernel(method: str, masked: bool, fast_math: bool) -> Any:
    """Perspective SSAO, one thread a pixel, each tap one read of a clamped texel quad
    (:func:`quad_plane_kernel`), so a tap needs no edge addressing: the tap position is
    clamped to the quads, where a clamped quad's texels do not depend on the weights. The
    results of :func:`ssao_plain_kernel` with clamp edges, to float32 rounding.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"

        @wp.func
        def lookup(quads: wp.array(dtype=wp.vec4), um: float, vm: float, wm: float,
                   hm: float, row: float) -> float:
            """Clamped bilinear depth at tap coordinates (um, vm) = SPEC's (x', y') − ½.

            The lower bound sits just inside −1.5, which would round (ties to even) to −2.
            """
            uc = wp.clamp(um, -1.49, wm)
            vc = wp.clamp(vm, -1.49, hm)
            x0 = floor_small(uc)
            y0 = floor_small(vc)
            wx = (uc - x0) + 0.5
            wy = (vc - y0) + 0.5
            q = quads[int(y0 * row + (x0 + (row + 1.0)))]
            # SPEC's convex blend (as the plain kernel): exact at the texels, and its error
            # scales with the result even where neighbouring depths differ by far
            top = q[0] * (1.0 - wx) + q[1] * wx
            bottom = q[2] * (1.0 - wx) + q[3] * wx
            return top * (1.0 - wy) + bottom * wy

        @wp.kernel(module="unique", module_options={**_OPTIONS, "fast_math": fast_math})
        def ssao(depth: wp.array2d(dtype=float), quads: wp.array(dtype=wp.vec4),
                 normals: wp.array3d(dtype=float), mask: wp.array2d(dtype=wp.uint8),
                 offsets: wp.array(dtype=wp.vec4), rotation: wp.array(dtype=wp.vec2),
                 cam: Cam, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            h = depth.shape[0]
            w = depth.shape[1]
            row = float(w + 1)
            wm = float(w) - 1.5
            hm = float(h) - 1.5
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            rot = rotation[(y % 4) * 4 + x % 4]
            pz = depth[y, x]
            ax = (float(x) + 0.5 - cam.cx) / cam.fx
            ay = (float(y) + 0.5 - cam.cy) / cam.fy
            count = offsets.shape[0]
            total = float(0.0)
            radius = cam.radius
            if wp.static(hemisphere):
                t = frame_tangent(n, rot[0], rot[1])
                b = wp.cross(n, t)
                # S scaled by (fx, fy, 1): the projection is then x' − ½ = S'x/Sz + cx − 1
                ex = wp.vec3(t[0] * cam.fx, b[0] * cam.fx, n[0] * cam.fx) * radius
                ey = wp.vec3(t[1] * cam.fy, b[1] * cam.fy, n[1] * cam.fy) * radius
                ez = wp.vec3(t[2], b[2], n[2]) * radius
                sx0 = ax * pz * cam.fx
                sy0 = ay * pz * cam.fy
                cxm = cam.cx - 1.0
                cym = cam.cy - 1.0
                near = cam.near
                for i in range(count):
                    k = offsets[i]
                    sx = ((sx0 + ex[0] * k[0]) + ex[1] * k[1]) + ex[2] * k[2]
                    sy = ((sy0 + ey[0] * k[0]) + ey[1] * k[1]) + ey[2] * k[2]
                    sz = ((pz + ez[0] * k[0]) + ez[1] * k[1]) + ez[2] * k[2]
                    inv = 1.0 / wp.max(sz, near)
                    zs = lookup(quads, sx * inv + cxm, sy * inv + cym, wm, hm, row)
                    # R/max(|Δz|, R) is 1 within R, so one smoothstep covers both cases
                    tw = wp.min(radius / wp.max(wp.abs(pz - zs), radius), 1.0)
                    weight = tw * tw * (3.0 - 2.0 * tw)
                    total += wp.where(zs <= sz - cam.bias and sz > near, weight, 0.0)
                out[y, x] = 1.0 - total / float(count)
            else:
                screen_r = radius * cam.fx / pz
                rc = rot[0] * screen_r
                rn = rot[1] * screen_r
                um0 = float(x) - 0.5
                vm0 = float(y) - 0.5
                inv_r = cam.inv_r
                ifx = 1.0 / cam.fx
                ify = 1.0 / cam.fy
                px = ax * pz * inv_r
                py = ay * pz * inv_r
                pzr = pz * inv_r
                for i in range(count):
                    k = offsets[i]
                    dx = k[0] * rc - k[1] * rn
                    dy = k[1] * rc + k[0] * rn
                    zr = lookup(quads, um0 + dx, vm0 + dy, wm, hm, row) * inv_r
                    # Q − P over R, with Q at the unclamped tap (as the reference)
                    vx = (ax + dx * ifx) * zr - px
                    vy = (ay + dy * ify) * zr - py
                    vz = zr - pzr
                    total += sao_term(vx * vx + vy * vy + vz * vz,
                                      vx * n[0] + vy * n[1] + vz * n[2], cam.bias_r)
                out[y, x] = sao_finish(total, cam)

        return ssao

    return _variant(("ssao_quad_perspective", method, masked, fast_math), build)


#: Largest box the denoise is compiled for as a fixed, unrolled size (larger: runtime loops).
DENOISE_STATIC_SIZE = 8


def denoise_kernel(masked: bool, fixed: int = 0) -> Any:
    """size×size box average over offsets −size//2 .. (size+1)//2 − 1, clamp edges.

    ``fixed`` > 0 compiles the unmasked interior for exactly that size (loops unrolled);
    0 loops over ``size`` at run time.
    """

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def denoise(ao: wp.array2d(dtype=float), mask: wp.array2d(dtype=wp.uint8), size: int,
                    out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = ao.shape[0]
            w = ao.shape[1]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            if wp.static(fixed > 0):
                size = wp.static(fixed)
            lo = size // 2
            hi = (size + 1) // 2 - 1
            num = float(0.0)
            den = float(0.0)
            if wp.static(not masked):
                if x >= lo and x + hi < w and y >= lo and y + hi < h:
                    # the box inside the image: no clamping, every texel counts
                    if wp.static(fixed > 0):
                        for j in range(wp.static(-(fixed // 2)), wp.static((fixed + 1) // 2)):
                            for i in range(wp.static(-(fixed // 2)),
                                           wp.static((fixed + 1) // 2)):
                                num += ao[y + j, x + i]
                    else:
                        for j in range(-lo, hi + 1):
                            for i in range(-lo, hi + 1):
                                num += ao[y + j, x + i]
                    out[y, x] = num / float(size * size)
                    return
            for j in range(-lo, hi + 1):
                yy = clamp_index(y + j, h)
                for i in range(-lo, hi + 1):
                    xx = clamp_index(x + i, w)
                    if wp.static(masked):
                        if mask[yy, xx] == wp.uint8(0):
                            num += ao[yy, xx]
                            den += 1.0
                    else:
                        num += ao[yy, xx]
                        den += 1.0
            out[y, x] = num / wp.max(den, 1.0)

        return denoise

    return _variant(("denoise", masked, fixed), build)


# -- stage 6: Phong composite -----------------------------------------------------------------


@wp.struct
class Phong:
    """Composite constants: weights, directions (view space), colours."""

    ka: float
    kd: float
    ks: float
    shininess: float
    light: wp.vec3
    light_colour: wp.vec3
    background: wp.vec3
    fx: float
    fy: float
    cx: float
    cy: float


def composite_kernel(has_ao: bool, specular: bool, perspective: bool, masked: bool) -> Any:
    """Phong → sRGB; the specular code exists only in the ``specular`` variant."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=_OPTIONS)
        def composite(albedo: wp.array3d(dtype=float), ao: wp.array2d(dtype=float),
                      normals: wp.array3d(dtype=float), depth: wp.array2d(dtype=float),
                      mask: wp.array2d(dtype=wp.uint8), ph: Phong,
                      out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x, 0] = ph.background[0]
                    out[y, x, 1] = ph.background[1]
                    out[y, x, 2] = ph.background[2]
                    return
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            ndl = wp.dot(n, ph.light)
            shade = ph.kd * wp.max(ndl, 0.0)
            if wp.static(has_ao):
                shade = shade + ph.ka * ao[y, x]
            alb = wp.vec3(albedo[y, x, 0], albedo[y, x, 1], albedo[y, x, 2])
            lin = wp.cw_mul(alb * shade, ph.light_colour)
            if wp.static(specular):
                if ndl > 0.0:
                    if wp.static(perspective):
                        z = depth[y, x]
                        p = wp.vec3((float(x) + 0.5 - ph.cx) * z / ph.fx,
                                    (float(y) + 0.5 - ph.cy) * z / ph.fy, z)
                        view = wp.normalize(-p)
                    else:
                        view = wp.vec3(0.0, 0.0, -1.0)
                    refl = n * (2.0 * ndl) - ph.light
                    rdv = wp.max(wp.dot(refl, view), 0.0)
                    lin = lin + ph.light_colour * (ph.ks * wp.pow(rdv, ph.shininess))
            out[y, x, 0] = wp.clamp(srgb_encode(lin[0]), 0.0, 1.0)
            out[y, x, 1] = wp.clamp(srgb_encode(lin[1]), 0.0, 1.0)
            out[y, x, 2] = wp.clamp(srgb_encode(lin[2]), 0.0, 1.0)

        return composite

    return _variant(("composite", has_ao, specular, perspective, masked), build)


def srgb_lut(linear: bool) -> np.ndarray:
    """Decoded value of each byte 0..255 (float32), from :func:`furao.colour.srgb_decode`."""
    c = np.arange(256, dtype=np.float64) / 255.0
    return (c if linear else colour.srgb_decode(c)).astype(np.float32)

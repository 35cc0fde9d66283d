# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp kernels of SPEC stage 3 in texture space: height, the separable blur, albedo."""

from typing import Any

import numpy as np
import warp as wp

from .common import OPTIONS, WHITE, XYZ_TO_RGB, address_of, lab_f_inverse, variant

wp.set_module_options(OPTIONS)

# -- stage 3: height, blur, albedo ------------------------------------------------------------


def height_kernel(invert: bool, normalize: bool) -> Any:
    """h = L*/100, optionally 1 − h, optionally (h − lo)/(hi − lo) with lo, hi on the device."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("height", invert, normalize), build)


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
#: Tap counts the fixed-count passes are compiled for: a shorter pass is padded with zero
#: weights on both sides to the next one (σ ≤ 1, ≤ 2, ≤ 3, ≤ 4), so that a σ slider compiles
#: at most four kernels per pass instead of one per radius (a Warp CPU module takes seconds).
BLUR_TAP_BUCKETS = (7, 13, 19, 25)


def padded_taps(weights: np.ndarray, most: int) -> np.ndarray:
    """``weights`` (odd length) centred in zeros to the smallest of BLUR_TAP_BUCKETS that holds
    them and is at most ``most``; unchanged where none is. A zero weight adds exactly 0 to a
    finite sum, so the padded pass gives the same result."""
    n = len(weights)
    size = next((b for b in BLUR_TAP_BUCKETS if n <= b <= most and (b - n) % 2 == 0), n)
    pad = (size - n) // 2
    return np.pad(np.asarray(weights), (pad, pad))


def blur_kernel(wrap: bool, vertical: bool, taps: int = 0) -> Any:
    """One pass of the separable blur: taps along x (rows) or y (columns).

    ``taps`` > 0 compiles the pass for exactly that many taps (one module per count, so per
    radius): a thread computes BLUR_OUTPUTS consecutive outputs along the pass from one
    window of taps + BLUR_OUTPUTS − 1 loads, loops unrolled (launch over
    (H, ceil(W / BLUR_OUTPUTS)) for rows, (ceil(H / BLUR_OUTPUTS), W) for columns). 0 loops
    over ``weights.shape[0]`` at run time, one output a thread (launch over (H, W)).
    """

    def build() -> Any:
        address = address_of(wrap)
        if taps > 0:
            return _blur_fixed(address, vertical, taps)

        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("blur", wrap, vertical, taps), build)


def _blur_fixed(address: Any, vertical: bool, taps: int) -> Any:
    """The fixed-count blur pass of :func:`blur_kernel` (``address``: the edge addressing)."""
    outs = BLUR_OUTPUTS
    span = taps + outs - 1  # the window a thread loads
    r = taps // 2

    @wp.kernel(module="unique",
               module_options={**OPTIONS, "max_unroll": max(span, 16)})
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



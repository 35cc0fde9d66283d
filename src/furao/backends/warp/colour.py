# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp kernels of SPEC stages 1-2: decode and CIE L*a*b* (one- and four-pixel kernels)."""

from typing import Any

import warp as wp

from .common import (
    OPTIONS,
    Y_ROW,
    lab_of_rgb,
    lstar_of_y,
    srgb_decode,
    variant,
)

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

        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("lab", str(dtype), scale, grey, linear, lstar_only, use_lut), build)


@wp.func
def word_byte(words: wp.array(dtype=wp.uint32), k: int, base: int) -> int:
    """Byte k (0..4·channels−1, little-endian) of the words from ``base`` on."""
    word = words[base + k // 4]
    return int((word >> wp.uint32(8 * (k % 4))) & wp.uint32(255))


def lstar_u8_kernel(channels: int) -> Any:
    """L* of a uint8 image, 4 pixels per thread: ``channels`` 32-bit words in, 4 floats out.

    ``lut`` maps a byte to its decoded (sRGB or linear) value, so no transfer function runs
    per pixel.
    """

    def build() -> Any:
        byte = word_byte

        @wp.func
        def one(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float), base: int,
                p: int) -> float:
            k = p * channels
            if wp.static(channels < 3):
                yv = lut[byte(words, k, base)]
            else:
                yv = (Y_ROW[0] * lut[byte(words, k, base)]
                      + Y_ROW[1] * lut[byte(words, k + 1, base)]
                      + Y_ROW[2] * lut[byte(words, k + 2, base)])
            return lstar_of_y(yv)

        options = {**OPTIONS, "fast_math": False}

        @wp.kernel(module="unique", module_options=options)
        def lstar4(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                   out: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            base = t * channels
            out[t] = wp.vec4(one(words, lut, base, 0), one(words, lut, base, 1),
                             one(words, lut, base, 2), one(words, lut, base, 3))

        return lstar4

    return variant(("lstar_u8", channels), build)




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

        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("lab_u8", channels), build)




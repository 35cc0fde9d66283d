"""Colour constants and reference formulas shared by every backend (SPEC stages 1, 2, 6).

The constants are the single source for all backends: the Warp kernels read them as
``wp.constant`` values and the OpenCL kernels receive them as ``#define``\\ s, so no backend
types a number of its own. The NumPy functions here are the executable form of the formulas;
they work in whatever float dtype they are given.
"""

from __future__ import annotations

import numpy as np

#: IEC 61966-2-1 linear sRGB → CIE XYZ (D65).
RGB_TO_XYZ = np.array(
    [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]],
    dtype=np.float64,
)
#: CIE XYZ → linear sRGB, the exact inverse of :data:`RGB_TO_XYZ`.
XYZ_TO_RGB = np.linalg.inv(RGB_TO_XYZ)

#: D65 white point from its chromaticity (0.3127, 0.3290), Y = 1, computed exactly.
WHITE_XY = (0.3127, 0.3290)
WHITE_XYZ = np.array(
    [WHITE_XY[0] / WHITE_XY[1], 1.0, (1.0 - WHITE_XY[0] - WHITE_XY[1]) / WHITE_XY[1]],
    dtype=np.float64,
)

#: CIE 015:2004 breakpoint of f(t): (6/29)^3, and the slope and offset of its linear branch.
LAB_DELTA = 6.0 / 29.0
LAB_EPSILON = LAB_DELTA**3
LAB_SLOPE = 1.0 / (3.0 * LAB_DELTA**2)
LAB_OFFSET = 4.0 / 29.0

#: sRGB transfer function (IEC 61966-2-1).
SRGB_DECODE_BREAK = 0.04045
SRGB_ENCODE_BREAK = 0.0031308
SRGB_LINEAR_SLOPE = 12.92
SRGB_GAMMA = 2.4
SRGB_A = 0.055


def srgb_decode(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] → linear values in [0, 1]."""
    return np.where(
        c <= SRGB_DECODE_BREAK,
        c / SRGB_LINEAR_SLOPE,
        ((np.maximum(c, SRGB_DECODE_BREAK) + SRGB_A) / (1.0 + SRGB_A)) ** SRGB_GAMMA,
    )


def srgb_encode(c: np.ndarray) -> np.ndarray:
    """Linear values → sRGB-encoded values (not clipped; negatives follow the linear branch)."""
    return np.where(
        c <= SRGB_ENCODE_BREAK,
        c * SRGB_LINEAR_SLOPE,
        (1.0 + SRGB_A) * np.maximum(c, SRGB_ENCODE_BREAK) ** (1.0 / SRGB_GAMMA) - SRGB_A,
    )


def lab_f(t: np.ndarray) -> np.ndarray:
    """CIE f(t): cube root above (6/29)^3, the continuous linear branch below."""
    return np.where(
        t > LAB_EPSILON, np.cbrt(np.maximum(t, LAB_EPSILON)), t * LAB_SLOPE + LAB_OFFSET
    )


def lab_f_inverse(f: np.ndarray) -> np.ndarray:
    """Inverse of :func:`lab_f`."""
    return np.where(f > LAB_DELTA, f * f * f, (f - LAB_OFFSET) / LAB_SLOPE)


def lstar_from_y(y: np.ndarray) -> np.ndarray:
    """Relative luminance Y (Yn = 1) → L* in [0, 100] for Y in [0, 1]."""
    return 116.0 * lab_f(y / WHITE_XYZ[1]) - 16.0


def rgb_linear_to_lab(rgb: np.ndarray) -> np.ndarray:
    """Linear sRGB (..., 3) → CIE L*a*b* (..., 3), D65 / 2°."""
    dtype = rgb.dtype
    xyz = rgb @ RGB_TO_XYZ.T.astype(dtype)
    f = lab_f(xyz / WHITE_XYZ.astype(dtype))
    lab = np.empty_like(f)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab


def lab_to_rgb_linear(lab: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (..., 3) → linear sRGB (..., 3), negative components clamped to 0."""
    dtype = lab.dtype
    fy = (lab[..., 0] + 16.0) / 116.0
    f = np.stack([fy + lab[..., 1] / 500.0, fy, fy - lab[..., 2] / 200.0], axis=-1)
    xyz = lab_f_inverse(f) * WHITE_XYZ.astype(dtype)
    return np.maximum(xyz @ XYZ_TO_RGB.T.astype(dtype), 0.0)


def byte_decode_table(linear: bool) -> np.ndarray:
    """Decoded value (float64, [0, 1]) of each uint8 code 0..255: code/255, then the sRGB
    decode unless ``linear``; the one table every backend's uint8 decode reads."""
    c = np.arange(256, dtype=np.float64) / 255.0
    return c if linear else srgb_decode(c)

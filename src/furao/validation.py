"""Checks on array inputs shared by every entry point: one-line errors naming what is wrong."""

from __future__ import annotations

import warnings

import numpy as np

#: Input dtypes an image may have, and the divisor that maps them to [0, 1].
IMAGE_SCALES: dict[str, float] = {"uint8": 255.0, "uint16": 65535.0}
FLOAT_DTYPES = ("float16", "float32", "float64")
#: Largest linear-light value an image may hold (10⁸ × white). L* of 10⁸ is about 5.4e4, so
#: height, depth, normals and every SSAO intermediate stay far inside float32's range.
MAX_LINEAR = 1e8


class FuraoError(ValueError):
    """Bad input: the message names what was wrong, on one line."""


class InputRangeWarning(UserWarning):
    """Encoded float input outside [0, 1] was clipped."""


def first_bad_index(mask: np.ndarray) -> str:
    """The index of the first True of a boolean array, as "(i, j, …)" for messages."""
    index = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return "(" + ", ".join(str(int(i)) for i in index) + ")"


def check_finite(name: str, array: np.ndarray) -> None:
    """Raise if ``array`` holds NaN or ±Inf, naming how many and the index of the first."""
    if array.dtype.kind != "f":
        return
    bad = ~np.isfinite(array)
    if bad.any():
        raise FuraoError(
            f"{name} has {int(bad.sum())} non-finite value(s) (NaN or Inf); "
            f"the first is at index {first_bad_index(bad)}"
        )


def as_image(image: object, *, name: str = "image", linear: bool = False) -> np.ndarray:
    """Check an image and return it as a C-contiguous (H, W, C) array, C in 1..4.

    uint8 / uint16 pass through; float16 becomes float32; float64 stays. Grey (H, W) becomes
    (H, W, 1). Encoded float input outside [0, 1] is clipped with an :class:`InputRangeWarning`
    counting the clipped values; ``linear`` input may exceed 1 (HDR).
    """
    if not isinstance(image, np.ndarray):
        try:
            image = np.asarray(image)
        except Exception as exc:  # noqa: BLE001 - any conversion failure is a bad input
            raise FuraoError(f"{name} is not an array: {exc}") from None
    a: np.ndarray = image
    if not a.dtype.isnative:
        a = a.astype(a.dtype.newbyteorder("="))  # big-endian data: every backend wants native
    if a.dtype.name not in IMAGE_SCALES and a.dtype.name not in FLOAT_DTYPES:
        raise FuraoError(
            f"{name} has unsupported dtype {a.dtype}: use uint8, uint16, float32 or float64"
        )
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise FuraoError(f"{name} must be H×W or H×W×C, got {a.ndim} dimension(s) {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise FuraoError(f"{name} is empty: shape {a.shape}")
    if not 1 <= a.shape[2] <= 4:
        raise FuraoError(
            f"{name} must have 1 (grey), 2 (grey+alpha), 3 (RGB) or 4 (RGBA) channels, "
            f"got {a.shape[2]}"
        )
    if a.dtype == np.float16:
        a = a.astype(np.float32)
    check_finite(name, a)
    if a.dtype.kind == "f":
        colour = a[..., : 3 if a.shape[2] >= 3 else 1]
        low = colour < 0.0 if linear else (colour < 0.0) | (colour > 1.0)
        count = int(low.sum())
        if linear:
            high = colour > MAX_LINEAR
            if high.any():
                raise FuraoError(
                    f"{name} (linear) has {int(high.sum())} value(s) above {MAX_LINEAR:g} "
                    f"(float32 intermediates would overflow); the first is at index "
                    f"{first_bad_index(high)}"
                )
        if count:
            if linear:
                raise FuraoError(
                    f"{name} (linear) has {count} negative value(s); the first is at index "
                    f"{first_bad_index(low)}"
                )
            warnings.warn(
                f"{name}: {count} sRGB value(s) outside [0, 1] were clipped",
                InputRangeWarning,
                stacklevel=3,
            )
            a = a.copy()
            a[..., : colour.shape[2]] = np.clip(colour, 0.0, 1.0)
        if a.shape[2] in (2, 4):
            alpha = a[..., -1]
            if np.any((alpha < 0.0) | (alpha > 1.0)):
                raise FuraoError(f"{name} has alpha values outside [0, 1]")
    return np.ascontiguousarray(a)


def alpha_mask(image: np.ndarray) -> np.ndarray | None:
    """The 'no surface' mask (uint8, 1 = empty) of a checked (H, W, C) image: alpha == 0."""
    if image.shape[2] not in (2, 4):
        return None
    mask = (image[..., -1] == 0).astype(np.uint8)
    return mask if mask.any() else None


def as_field(name: str, array: object, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """Check a float buffer (depth, normals, height, AO…) of an exact shape; cast to dtype."""
    a = np.asarray(array)
    if a.dtype.kind not in "fiu" or a.dtype == np.bool_:
        raise FuraoError(f"{name} has unsupported dtype {a.dtype}: use a float array")
    if a.shape != shape:
        raise FuraoError(f"{name} must have shape {shape}, got {a.shape}")
    if a.size == 0:
        raise FuraoError(f"{name} is empty: shape {a.shape}")
    check_finite(name, a)
    with np.errstate(over="ignore"):
        cast = np.ascontiguousarray(a, dtype=dtype)
    if cast.dtype != a.dtype and cast.dtype.kind == "f":
        bad = ~np.isfinite(cast)
        if bad.any():
            raise FuraoError(f"{name} has {int(bad.sum())} value(s) beyond the {cast.dtype} "
                             f"range; the first is at index {first_bad_index(bad)}")
    return cast


def as_plane(name: str, array: object, dtype: np.dtype) -> np.ndarray:
    """Check a 2-D float buffer of any non-empty shape; cast to dtype."""
    a = np.asarray(array)
    if a.ndim != 2:
        raise FuraoError(f"{name} must be a 2-D H×W array, got shape {a.shape}")
    return as_field(name, a, a.shape, dtype)


def as_mask(mask: object, shape: tuple[int, int]) -> np.ndarray | None:
    """Check a 'no surface' mask (True / nonzero = empty pixel) → uint8 or None if all set."""
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != shape:
        raise FuraoError(f"mask must have shape {shape}, got {m.shape}")
    if m.dtype.kind not in "biu":
        raise FuraoError(f"mask has unsupported dtype {m.dtype}: use bool or an integer array")
    m = np.ascontiguousarray(m != 0, dtype=np.uint8)
    return m if m.any() else None


def as_normals(name: str, normals: object, shape: tuple[int, int], dtype: np.dtype,
               mask: np.ndarray | None) -> np.ndarray:
    """Check a unit-normal buffer (H, W, 3); zero-length normals on unmasked pixels are errors.

    Normals are renormalised in float64 before the cast, so slightly off-unit input is fine.
    """
    n = as_field(name, normals, (*shape, 3), np.dtype(np.float64))
    # the length scaled by the largest component, so that it never overflows (a finite
    # 1e200 normal is still a direction) or underflows
    big = np.abs(n).max(axis=-1, keepdims=True)
    scaled = n / np.where(big > 0.0, big, 1.0)
    length = big[..., 0] * np.sqrt(np.sum(scaled * scaled, axis=-1))
    bad = length < 1e-12
    if mask is not None:
        bad &= mask == 0
    if bad.any():
        raise FuraoError(
            f"{name} has {int(bad.sum())} zero-length (< 1e-12) normal(s) on unmasked "
            f"pixels; the first is at index {first_bad_index(bad)}"
        )
    n = scaled / np.maximum(np.sqrt(np.sum(scaled * scaled, axis=-1)), 1e-300)[..., None]
    if mask is not None:
        n[mask != 0] = (0.0, 0.0, -1.0)
    return np.ascontiguousarray(n, dtype=dtype)

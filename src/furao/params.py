"""Typed, frozen, validated value objects: the parameters of every stage.

Each class checks its fields on construction; a bad value raises :class:`furao.FuraoError`
(a ``ValueError``) naming the field, the value and the allowed range, e.g.
``SSAOParams.radius = -1.0 is out of range: must be > 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .validation import FuraoError

Edge = Literal["clamp", "wrap"]
Method = Literal["hemisphere", "sao"]
Precision = Literal["float32", "float64"]
Specular = Literal["phong", "kajiya-kay"]

EDGES: tuple[str, ...] = ("clamp", "wrap")
METHODS: tuple[str, ...] = ("hemisphere", "sao")
PRECISIONS: tuple[str, ...] = ("float32", "float64")
SPECULARS: tuple[str, ...] = ("phong", "kajiya-kay")

#: Largest kernel any estimator accepts (the converged references use 4096).
MAX_SAMPLES = 65536
#: Largest box-denoise footprint, pixels.
MAX_BLUR = 64
#: Largest Phong weight (ka, kd, ks) and light colour component: with linear albedo up to
#: 10⁸ (validation.MAX_LINEAR) every composite intermediate stays finite in float32.
MAX_PHONG = 1000.0
#: Phong exponent range: below 1e-3 a float32 r^s is 1 for every r > 0.
MIN_SHININESS, MAX_SHININESS = 1e-3, 1e4
#: Camera scale range (pixel size, focal lengths in pixels) and principal point bound, so that
#: projected positions stay finite in float32.
MIN_CAMERA_SCALE, MAX_CAMERA_SCALE, MAX_PRINCIPAL = 1e-6, 1e9, 1e9


def _fail(owner: str, name: str, value: object, allowed: str) -> FuraoError:
    return FuraoError(f"{owner}.{name} = {value!r} is out of range: must be {allowed}")


def check_real(
    owner: str,
    name: str,
    value: object,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``value`` as a finite float inside [lo, hi] (open ends where asked), else raise."""
    allowed = " and ".join(
        part
        for part in (
            None if lo is None else (f"> {lo:g}" if lo_open else f">= {lo:g}"),
            None if hi is None else (f"< {hi:g}" if hi_open else f"<= {hi:g}"),
        )
        if part
    ) or "a finite number"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(owner, name, value, f"a real number ({allowed})")
    v = float(value)
    if not math.isfinite(v):
        raise _fail(owner, name, value, f"finite ({allowed})")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise _fail(owner, name, value, allowed)
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise _fail(owner, name, value, allowed)
    return v


def check_int(owner: str, name: str, value: object, *, lo: int, hi: int) -> int:
    """Return ``value`` as an int inside [lo, hi], else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise _fail(owner, name, value, f"an integer in [{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise _fail(owner, name, value, f"an integer in [{lo}, {hi}]")
    return int(value)


def check_choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise."""
    if value not in choices:
        raise _fail(owner, name, value, "one of " + ", ".join(repr(c) for c in choices))
    return str(value)


def check_vector(
    owner: str, name: str, value: object, *, nonneg: bool = False, unit: bool = False,
    hi: float | None = None,
) -> tuple[float, float, float]:
    """Return a 3-vector of finite floats (normalised if ``unit``; each <= ``hi``), else raise.

    A direction is normalised after scaling by its largest component, so neither 1e200 nor
    1e-200 components overflow or underflow; it must be non-zero relative to that scale.
    """
    if isinstance(value, (str, bytes)):
        raise _fail(owner, name, value, "a sequence of 3 real numbers")
    try:
        vec = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(owner, name, value, "a sequence of 3 real numbers") from None
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise _fail(owner, name, value, "a sequence of 3 finite real numbers")
    if nonneg and np.any(vec < 0):
        raise _fail(owner, name, value, "3 numbers >= 0")
    if hi is not None and np.any(vec > hi):
        raise _fail(owner, name, value, f"3 numbers <= {hi:g}")
    if unit:
        big = float(np.abs(vec).max())
        if big == 0.0:
            raise _fail(owner, name, value, "a non-zero direction")
        vec = vec / big
        vec = vec / float(np.sqrt(np.dot(vec, vec)))
    return (float(vec[0]), float(vec[1]), float(vec[2]))


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class SSAOParams:
    """Screen-space ambient occlusion (SPEC stage 5).

    Lengths (``radius``, ``height_scale``, ``bias``) are in view-space units: pixels in the
    texture view, scene units on a model.
    """

    samples: int = 64
    """Kernel size N, 1 .. 65536."""
    radius: float = 12.0
    """World radius R of the sampled neighbourhood, > 0."""
    method: Method = "hemisphere"
    """"hemisphere" (the paper's SSAO) or "sao" (Scalable Ambient Obscurance)."""
    height_scale: float = 24.0
    """Height scale s: the height map's 0..1 becomes 0..s of relief, >= 0."""
    bias: float = 0.25
    """Depth bias (hemisphere) / normal bias (sao), >= 0."""
    intensity: float = 4.0
    """SAO intensity, >= 0 (the hemisphere estimator ignores it). SAO's sum scales as 1/R,
    so a larger radius wants a proportionally larger intensity for the same darkness."""
    power: float = 1.0
    """SAO contrast exponent, > 0 (the hemisphere estimator ignores it)."""
    blur: int = 4
    """Box-denoise footprint b in pixels, 0 .. 64; 0 and 1 skip the pass."""
    seed: int = 0
    """Seed of the host-made sample kernel and rotation tile, >= 0."""

    def __post_init__(self) -> None:
        o = "SSAOParams"
        _set(self, "samples", check_int(o, "samples", self.samples, lo=1, hi=MAX_SAMPLES))
        _set(self, "radius", check_real(o, "radius", self.radius, lo=0.0, lo_open=True))
        _set(self, "method", check_choice(o, "method", self.method, METHODS))
        _set(self, "height_scale", check_real(o, "height_scale", self.height_scale, lo=0.0))
        _set(self, "bias", check_real(o, "bias", self.bias, lo=0.0))
        _set(self, "intensity", check_real(o, "intensity", self.intensity, lo=0.0))
        _set(self, "power", check_real(o, "power", self.power, lo=0.0, lo_open=True))
        _set(self, "blur", check_int(o, "blur", self.blur, lo=0, hi=MAX_BLUR))
        _set(self, "seed", check_int(o, "seed", self.seed, lo=0, hi=2**63 - 1))

    @classmethod
    def preset(cls, name: str, **overrides: object) -> SSAOParams:
        """The named settings "draft", "default" or "quality" (:mod:`furao.presets`), with
        any field overridden."""
        from .presets import preset_fields

        return cls(**{**preset_fields(name), **overrides})

    @property
    def denoises(self) -> bool:
        """Whether the box-denoise pass runs (``blur >= 2``)."""
        return self.blur >= 2


@dataclass(frozen=True)
class PhongComposite:
    """Phong composite (SPEC stage 6): ambient from AO, diffuse and specular from the light.

    Directions are in view space (camera looks along +z, y down); ``light_dir`` points from the
    surface toward the light and is normalised on construction.
    """

    ka: float = 0.6
    """Ambient weight (multiplies the AO term), >= 0."""
    kd: float = 0.6
    """Diffuse weight, >= 0."""
    ks: float = 0.0
    """Specular weight, >= 0; 0 runs no specular code."""
    shininess: float = 32.0
    """Phong exponent, > 0."""
    light_dir: tuple[float, float, float] = (-0.35, -0.45, -0.82)
    """Direction to the light (view space), any non-zero length."""
    light_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Linear RGB light colour, each >= 0."""
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """sRGB colour of masked pixels, each in [0, 1]."""
    specular: Specular = "phong"
    """"phong", or "kajiya-kay": the highlight along the strand tangent (furao.direction)."""

    def __post_init__(self) -> None:
        o = "PhongComposite"
        check_choice(o, "specular", self.specular, SPECULARS)
        for name in ("ka", "kd", "ks"):
            _set(self, name, check_real(o, name, getattr(self, name), lo=0.0, hi=MAX_PHONG))
        _set(self, "shininess", check_real(o, "shininess", self.shininess, lo=MIN_SHININESS,
                                           hi=MAX_SHININESS))
        _set(self, "light_dir", check_vector(o, "light_dir", self.light_dir, unit=True))
        _set(self, "light_color", check_vector(o, "light_color", self.light_color, nonneg=True,
                                               hi=MAX_PHONG))
        bg = check_vector(o, "background", self.background, nonneg=True)
        if max(bg) > 1.0:
            raise _fail(o, "background", self.background, "3 numbers in [0, 1]")
        _set(self, "background", bg)

    @property
    def strands(self) -> bool:
        """Whether the Kajiya–Kay strand highlight runs (needs the direction field)."""
        return self.specular == "kajiya-kay" and self.ks > 0.0

    @property
    def needs_ao(self) -> bool:
        """Whether the ambient term (and hence SSAO) contributes (``ka > 0``)."""
        return self.ka > 0.0


@dataclass(frozen=True)
class Camera:
    """Projection of the view-space surface to pixels (SPEC stage 4).

    Use :meth:`orthographic` (the texture view: pixel size 1, lengths in pixels) or
    :meth:`perspective` (intrinsics in pixels; the camera looks along +z, y down).
    """

    kind: Literal["orthographic", "perspective"] = "orthographic"
    pixel_size: float = 1.0
    """Orthographic: view-space length of one pixel, > 0."""
    fx: float = 1.0
    fy: float = 1.0
    cx: float = 0.0
    cy: float = 0.0
    near: float = field(default=1e-6)
    """Perspective: points closer than this (z <= near) never occlude, > 0."""

    def __post_init__(self) -> None:
        o = "Camera"
        check_choice(o, "kind", self.kind, ("orthographic", "perspective"))
        for name in ("pixel_size", "fx", "fy"):
            _set(self, name, check_real(o, name, getattr(self, name), lo=MIN_CAMERA_SCALE,
                                        hi=MAX_CAMERA_SCALE))
        for name in ("cx", "cy"):
            _set(self, name, check_real(o, name, getattr(self, name), lo=-MAX_PRINCIPAL,
                                        hi=MAX_PRINCIPAL))
        _set(self, "near", check_real(o, "near", self.near, lo=0.0, lo_open=True, hi=1e30))

    @classmethod
    def orthographic(cls, pixel_size: float = 1.0) -> Camera:
        """Orthographic camera; pixel (x, y) sits at ((x+0.5)·px, (y+0.5)·px)."""
        return cls(kind="orthographic", pixel_size=pixel_size)

    @classmethod
    def perspective(cls, fx: float, fy: float, cx: float, cy: float) -> Camera:
        """Pinhole camera with focal lengths and principal point in pixels."""
        return cls(kind="perspective", fx=fx, fy=fy, cx=cx, cy=cy)

    @property
    def is_perspective(self) -> bool:
        return self.kind == "perspective"

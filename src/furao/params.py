"""Typed, frozen, validated value objects: the parameters of every stage.

Each class checks its fields on construction; a bad value raises :class:`furao.FuraoError`
(a ``ValueError``) naming the field, the value and the allowed range, e.g.
``SSAOParams.radius = -1.0 is out of range: must be > 0``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np

from .validation import FuraoError

Edge = Literal["clamp", "wrap"]
Method = Literal["hemisphere", "sao", "horizon"]
Precision = Literal["float32", "float64"]
Specular = Literal["phong", "kajiya-kay"]

EDGES: tuple[str, ...] = ("clamp", "wrap")
METHODS: tuple[str, ...] = ("hemisphere", "sao", "horizon")
#: The :class:`SSAOParams` fields only some estimators read, by estimator (every one reads
#: radius, height_scale, blur and seed); the others leave the AO unchanged whatever they hold.
METHOD_FIELDS: dict[str, tuple[str, ...]] = {
    "hemisphere": ("samples", "bias"),
    "sao": ("samples", "bias", "intensity", "power"),
    "horizon": ("slices", "steps"),
}


def unread_fields(method: str) -> tuple[str, ...]:
    """The :data:`METHOD_FIELDS` of other estimators that ``method`` does not read, in the
    table's order."""
    reads = METHOD_FIELDS[method]
    return tuple(dict.fromkeys(f for fields in METHOD_FIELDS.values() for f in fields
                               if f not in reads))
PRECISIONS: tuple[str, ...] = ("float32", "float64")
SPECULARS: tuple[str, ...] = ("phong", "kajiya-kay")

#: Largest kernel any estimator accepts (the converged references use 4096).
MAX_SAMPLES = 65536
#: Largest box-denoise footprint, pixels.
MAX_BLUR = 64
#: Largest horizon slices S and steps per side M.
MAX_SLICES = 256
MAX_STEPS = 1024
#: Largest radius and height scale (pixels or scene units): float32 tops out at 3.4e38, so
#: 1e30 leaves a factor of 3e8 of headroom for every product of a length with a focal
#: length, a pixel count or a sample count, and every intermediate stays finite.
MAX_LENGTH = 1e30
#: Largest height scale: the texture view's base depth z0 − s = 1 is computed from
#: z0 = 1 + s, exact in float64 only while s < 2^53, so 1e15 keeps every depth >= 1.
MAX_HEIGHT_SCALE = 1e15
#: Largest relative length, percent of the texture's shorter side.
MAX_PERCENT = 1000.0
LengthUnit = Literal["%"]
#: Default radius and height scale, percent of the texture's shorter side (chosen from the
#: measurements in docs/benchmarks.md: at 256 px they are 12 px and 24 px).
DEFAULT_RADIUS_PERCENT = 4.6875
DEFAULT_HEIGHT_SCALE_PERCENT = 9.375
#: With a relative radius, ``bias`` and ``intensity`` are those of a texture whose shorter
#: side is this many pixels, and scale with the texture (SAO's sum scales as 1/R).
REFERENCE_SIDE = 256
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


#: Largest Gaussian σ, pixels (a blur is O(σ) per pixel).
MAX_SIGMA = 1024.0
#: Smallest non-zero Gaussian σ, pixels: below 0.1 px a blur is the identity to float64
#: precision anyway, and below about 1e-154 σ² underflows and the Gaussian is undefined (0/0).
MIN_SIGMA = 1e-3


def check_sigma(owner: str, name: str, value: object, *, hi: float = MAX_SIGMA,
                zero: bool = True) -> float:
    """A Gaussian σ in pixels: 0 (no blur; only where ``zero``) or MIN_SIGMA .. ``hi``."""
    allowed = (f"0 or >= {MIN_SIGMA:g}" if zero else f">= {MIN_SIGMA:g}") + f" and <= {hi:g}"
    sigma = check_real(owner, name, value, lo=0.0, hi=hi)
    if (sigma != 0.0 or not zero) and sigma < MIN_SIGMA:
        raise _fail(owner, name, value, allowed)
    return sigma


def check_int(owner: str, name: str, value: object, *, lo: int, hi: int) -> int:
    """Return ``value`` as an int inside [lo, hi], else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise _fail(owner, name, value, f"an integer in [{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise _fail(owner, name, value, f"an integer in [{lo}, {hi}]")
    return int(value)


def check_flag(owner: str, name: str, value: object) -> bool:
    """Return ``value`` as a bool if it is True or False (NumPy's too), else raise."""
    if not isinstance(value, (bool, np.bool_)):
        raise _fail(owner, name, value, "True or False")
    return bool(value)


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
    if isinstance(value, (str, bytes)) or any(isinstance(v, (bool, np.bool_, str, bytes))
                                              for v in np.ravel(np.asarray(value, dtype=object))):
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
class Length:
    """A length relative to the texture: ``value`` percent of its shorter side.

    ``Length.parse`` reads ``"12px"`` / ``"12"`` (pixels, returned as a float) and ``"2.3%"``
    (a :class:`Length`). A Length is resolved to pixels by :meth:`pixels`;
    :meth:`SSAOParams.in_pixels` resolves every relative field at once.
    """

    value: float
    """Percent of the texture's shorter side, >= 0 and <= 1000."""
    unit: LengthUnit = "%"

    def __post_init__(self) -> None:
        check_choice("Length", "unit", self.unit, ("%",))
        _set(self, "value", check_real("Length", "value", self.value, lo=0.0, hi=MAX_PERCENT))

    @staticmethod
    def parse(text: str) -> float | Length:
        """``"12px"`` or ``"12"`` → 12.0 (pixels); ``"2.3%"`` → Length(2.3); else ValueError."""
        raw = str(text).strip().lower()
        number, relative = raw, False
        if raw.endswith("%"):
            number, relative = raw[:-1], True
        elif raw.endswith("px"):
            number = raw[:-2]
        try:
            value = float(number)
        except ValueError:
            raise ValueError(f"length {text!r}: use pixels ('12px' or '12') or a percentage "
                             "of the texture's shorter side ('2.3%')") from None
        return Length(value) if relative else value

    def pixels(self, width: int, height: int) -> float:
        """This length in pixels of a ``width`` × ``height`` texture."""
        return self.value / 100.0 * min(int(width), int(height))

    def __str__(self) -> str:
        return f"{self.value:g}%"

    def __format__(self, spec: str) -> str:
        return f"{self.value:{spec or 'g'}}%"

    def __float__(self) -> float:
        raise ValueError(f"{self} is relative to the texture: resolve it with "
                         "SSAOParams.in_pixels(width, height) before use")


def check_length(owner: str, name: str, value: object, *, lo_open: bool,
                 hi: float = MAX_LENGTH) -> float | Length:
    """A length field: a number (pixels / scene units), a string ('12px', '2.3%') or a Length."""
    if isinstance(value, str):
        try:
            value = Length.parse(value)
        except ValueError:
            raise _fail(owner, name, value, "a real number, 'Npx' or 'N%' "
                        f"(N in 0 .. {MAX_PERCENT:g})") from None
    if isinstance(value, Length):
        if lo_open and value.value == 0.0:
            raise _fail(owner, name, str(value), "> 0%")
        return value
    return check_real(owner, name, value, lo=0.0, lo_open=lo_open, hi=hi)


class LengthField:
    """A dataclass field holding a length: set from a number (pixels / scene units), a
    string ("12px", "2.3%") or a :class:`Length`, read back as ``float | Length`` (checked
    with :func:`check_length` on every assignment, so a string never stays)."""

    def __init__(self, default: float | Length, *, lo_open: bool,
                 hi: float = MAX_LENGTH) -> None:
        self._default, self._lo_open, self._hi = default, lo_open, hi

    def __set_name__(self, owner: type, name: str) -> None:
        self._owner, self._name, self._slot = owner.__name__, name, "_" + name

    def __get__(self, obj: object | None, objtype: type | None = None) -> float | Length:
        if obj is None:  # the class attribute: the dataclass's default
            return self._default
        value: float | Length = obj.__dict__[self._slot]
        return value

    def __set__(self, obj: object, value: float | Length | str) -> None:
        obj.__dict__[self._slot] = check_length(self._owner, self._name, value,
                                                lo_open=self._lo_open, hi=self._hi)


@dataclass(frozen=True)
class SSAOParams:
    """Screen-space ambient occlusion (SPEC stage 5).

    Lengths (``radius``, ``height_scale``, ``bias``) are numbers in view-space units (pixels
    in the texture view, scene units on a model), or, for ``radius`` and ``height_scale``,
    relative to the texture: a :class:`Length` or a string such as ``"2.3%"`` (percent of the
    texture's shorter side) or ``"12px"``. The defaults are relative, so that the same photo
    at two resolutions gets the same AO; :meth:`in_pixels` resolves them (the pipeline does
    this for you). The defaults were chosen from measurement (docs/benchmarks.md).
    """

    samples: int = 64
    """Kernel size N of "hemisphere" and "sao", 1 .. 65536 ("horizon" uses slices × steps)."""
    radius: LengthField = LengthField(Length(DEFAULT_RADIUS_PERCENT), lo_open=True)
    """World radius R of the sampled neighbourhood, > 0 and <= 1e30; or a Length (> 0 %)."""
    method: Method = "horizon"
    """"horizon" (horizon-based, converges to the ray-traced AO), "hemisphere" (the paper's
    SSAO) or "sao" (Scalable Ambient Obscurance)."""
    height_scale: LengthField = LengthField(Length(DEFAULT_HEIGHT_SCALE_PERCENT),
                                            lo_open=False, hi=MAX_HEIGHT_SCALE)
    """Height scale s: the height map's 0..1 becomes 0..s of relief, >= 0 and <= 1e15; or a
    Length."""
    bias: float = 0.25
    """Depth bias (hemisphere) / normal bias (sao), >= 0 (the horizon estimator has none)."""
    intensity: float = 4.0
    """SAO intensity, >= 0 (the other estimators ignore it). SAO's sum scales as 1/R,
    so a larger radius wants a proportionally larger intensity for the same darkness."""
    power: float = 1.0
    """SAO contrast exponent, > 0 (the other estimators ignore it)."""
    blur: int = 0
    """Box-denoise footprint b in pixels, 0 .. 64; 0 and 1 skip the pass."""
    seed: int = 0
    """Seed of the host-made samples and per-pixel rotations / jitter, >= 0."""
    slices: int = 2
    """Horizon: slices S (screen directions over a half turn), 1 .. 256."""
    steps: int = 16
    """Horizon: depth taps M per side of each slice, 1 .. 1024 (N = 2·S·M taps a pixel)."""

    def __post_init__(self) -> None:
        o = "SSAOParams"
        _set(self, "samples", check_int(o, "samples", self.samples, lo=1, hi=MAX_SAMPLES))
        _set(self, "method", check_choice(o, "method", self.method, METHODS))
        _set(self, "bias", check_real(o, "bias", self.bias, lo=0.0, hi=MAX_LENGTH))
        _set(self, "intensity", check_real(o, "intensity", self.intensity, lo=0.0,
                                           hi=MAX_LENGTH))
        _set(self, "power", check_real(o, "power", self.power, lo=0.0, lo_open=True,
                                       hi=MAX_LENGTH))
        _set(self, "blur", check_int(o, "blur", self.blur, lo=0, hi=MAX_BLUR))
        _set(self, "seed", check_int(o, "seed", self.seed, lo=0, hi=2**63 - 1))
        _set(self, "slices", check_int(o, "slices", self.slices, lo=1, hi=MAX_SLICES))
        _set(self, "steps", check_int(o, "steps", self.steps, lo=1, hi=MAX_STEPS))

    @classmethod
    def preset(cls, name: str, **overrides: object) -> SSAOParams:
        """The named settings "draft", "default" or "quality" (:mod:`furao.presets`), with
        any field overridden."""
        from .presets import preset_fields

        unknown = sorted(set(overrides) - {f.name for f in fields(cls)})
        if unknown:
            raise FuraoError(f"SSAOParams.preset: unknown field(s) {', '.join(unknown)}: use "
                             + ", ".join(f.name for f in fields(cls)))
        return cls(**{**preset_fields(name), **overrides})

    @property
    def denoises(self) -> bool:
        """Whether the box-denoise pass runs (``blur >= 2``)."""
        return self.blur >= 2

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling: the lengths through their fields (a pickle from before they were
        :class:`LengthField` s holds them under their own names)."""
        state = dict(state)
        for name in ("radius", "height_scale"):
            if name in state:
                state["_" + name] = state.pop(name)
        self.__dict__.update(state)

    @property
    def is_relative(self) -> bool:
        """Whether ``radius`` or ``height_scale`` is relative to the texture's size."""
        return isinstance(self.radius, Length) or isinstance(self.height_scale, Length)

    @property
    def taps(self) -> int:
        """Depth taps a pixel: 2·S·M for "horizon", N otherwise."""
        return 2 * self.slices * self.steps if self.method == "horizon" else self.samples

    @property
    def label(self) -> str:
        """The estimator and its size, e.g. "horizon, S = 2, M = 16" or "sao, N = 64"."""
        if self.method == "horizon":
            return f"horizon, S = {self.slices}, M = {self.steps}"
        return f"{self.method}, N = {self.samples}"

    def in_pixels(self, width: int, height: int, *, perspective: bool = False,
                  model_view: bool = False) -> SSAOParams:
        """These parameters with relative lengths resolved against a ``width`` × ``height``
        texture (percent of its shorter side); absolute ones are kept, so this is the
        identity where nothing is relative. With a relative radius, ``bias`` and
        ``intensity`` are read as those of a 256-px texture and scale with its shorter side
        (so that SAO, whose sum scales as 1/R, keeps its darkness). ``perspective``: the
        radius is for a perspective view, which takes scene units only (a relative radius
        raises ValueError). ``model_view``: the lengths are for a model's view, which takes
        scene units only (a relative radius or height scale raises ValueError)."""
        if not self.is_relative:
            return self
        if model_view:
            name = "radius" if isinstance(self.radius, Length) else "height_scale"
            raise ValueError(f"SSAOParams.{name} = {getattr(self, name)}: a model's view takes "
                             "lengths in scene units, not relative to the texture (render_scene "
                             "converts texels to scene units)")
        width = check_int("SSAOParams.in_pixels", "width", width, lo=1, hi=2**31 - 1)
        height = check_int("SSAOParams.in_pixels", "height", height, lo=1, hi=2**31 - 1)
        if perspective and isinstance(self.radius, Length):
            raise ValueError(f"SSAOParams.radius = {self.radius}: a perspective view takes "
                             "its radius in scene units, not relative to the texture")
        changes: dict[str, float] = {
            name: value.pixels(width, height) for name in ("radius", "height_scale")
            if isinstance(value := getattr(self, name), Length)}
        if isinstance(self.radius, Length):  # bias and intensity follow the radius
            k = min(int(width), int(height)) / REFERENCE_SIDE
            changes.update(bias=self.bias * k, intensity=self.intensity * k)
        # bias and intensity are valid already and are set without validating again (which
        # keeps values a caller set on purpose); the lengths are checked as they are set
        out = copy.copy(self)
        for name, value in changes.items():
            _set(out, name, float(value))
        return out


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
        _set(self, "specular", check_choice(o, "specular", self.specular, SPECULARS))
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
        _set(self, "kind", check_choice(o, "kind", self.kind, ("orthographic", "perspective")))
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
    def perspective(cls, fx: float, fy: float, cx: float, cy: float, *,
                    near: float | None = None) -> Camera:
        """Pinhole camera with focal lengths and principal point in pixels; ``near`` (view
        units, None: the field's default)."""
        extra = {} if near is None else {"near": near}
        return cls(kind="perspective", fx=fx, fy=fy, cx=cx, cy=cy, **extra)

    @property
    def is_perspective(self) -> bool:
        return self.kind == "perspective"


#: The paper's SSAO as furao ran it by default before the horizon estimator: hemisphere,
#: N = 64, R = 12 px, height scale 24 px, 4×4 box denoise. The fixed-preset benchmarks
#: (stage table, scaling, height) keep timing it, so their results stay comparable.
PAPER_PRESET = SSAOParams(method="hemisphere", samples=64, radius=12.0, height_scale=24.0,
                          blur=4)

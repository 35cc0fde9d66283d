"""The viewer's settings: every control of the page, checked by the typed API.

The page sends changes as ``{name: value}``; :meth:`Settings.apply` merges them and builds
:class:`~furao.SSAOParams`, :class:`~furao.PhongComposite` and the texture options, so a
refused value raises the same one-line ``ValueError`` as the library (the old settings stay).
:data:`CONTROLS` describes the controls to the page, :func:`page_controls` for one texture
(the slider ranges are only the page's, widened to reach a large texture's lengths; the
boxes accept anything the typed API does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from ..params import (
    EDGES,
    METHODS,
    SPECULARS,
    Edge,
    Length,
    PhongComposite,
    SSAOParams,
    check_choice,
    check_real,
    check_sigma,
)
from ..validation import FuraoError

#: What the page can show.
DISPLAYS: tuple[str, ...] = ("composite", "texture", "height", "ao", "albedo", "normals",
                             "panel")
#: Model camera limits: pitch in degrees, zoom as a factor of the default framing.
MAX_PITCH = 85.0
ZOOM_RANGE = (0.3, 3.0)

_SSAO_FIELDS = ("method", "slices", "steps", "samples", "radius", "height_scale", "bias",
                "intensity", "power", "blur")
_PHONG_FIELDS = ("ka", "kd", "ks", "shininess", "specular", "light")
_TEXTURE_FIELDS = ("sigma", "invert", "normalize", "edge")
_CAMERA_FIELDS = ("yaw", "pitch", "zoom")


def _range(name: str, label: str, lo: float, hi: float, step: float,
           integer: bool = False) -> dict[str, Any]:
    return {"name": name, "label": label, "kind": "range", "min": lo, "max": hi, "step": step,
            "integer": integer}


def _choice(name: str, label: str, choices: tuple[str, ...]) -> dict[str, Any]:
    return {"name": name, "label": label, "kind": "choice", "choices": list(choices)}


def _flag(name: str, label: str) -> dict[str, Any]:
    return {"name": name, "label": label, "kind": "bool"}


#: The page's control groups (name, label, kind, slider range).
CONTROLS: tuple[tuple[str, tuple[dict[str, Any], ...]], ...] = (
    ("ambient occlusion", (
        _choice("method", "estimator", METHODS),
        _range("slices", "slices S (horizon)", 1, 32, 1, integer=True),
        _range("steps", "steps per side M (horizon)", 1, 64, 1, integer=True),
        _range("samples", "samples N (hemisphere, sao)", 1, 256, 1, integer=True),
        _range("radius", "radius R, px", 0.5, 64.0, 0.5),
        _range("height_scale", "height scale, px", 0.0, 96.0, 0.5),
        _range("bias", "bias (hemisphere, sao)", 0.0, 4.0, 0.05),
        _range("intensity", "intensity (sao)", 0.0, 16.0, 0.1),
        _range("power", "power (sao)", 0.1, 4.0, 0.05),
        _range("blur", "denoise box, px", 0, 16, 1, integer=True),
    )),
    ("texture", (
        _range("sigma", "de-shading σ, px", 0.0, 32.0, 0.25),
        _flag("invert", "dark fur is high"),
        _flag("normalize", "min–max stretch height"),
        _choice("edge", "edge mode", EDGES),
    )),
    ("shading", (
        _range("ka", "ka (ambient)", 0.0, 2.0, 0.01),
        _range("kd", "kd (diffuse)", 0.0, 2.0, 0.01),
        _range("ks", "ks (specular)", 0.0, 2.0, 0.01),
        _range("shininess", "shininess", 1.0, 256.0, 1.0),
        _choice("specular", "specular model", SPECULARS),
    )),
)


#: Controls whose box also takes "N%" (of the texture's shorter side) and "Npx".
LENGTHS = ("radius", "height_scale")
#: Controls whose slider reaches at least twice the first frame's value (lengths, and the
#: bias and intensity that scale with the radius): the relative defaults of a large photo
#: are past the fixed ranges.
_WIDENED = (*LENGTHS, "bias", "intensity")


def _nice_above(value: float) -> float:
    """The smallest 1, 2 or 5 × 10^k at or above ``value`` (> 0)."""
    power = 10.0 ** math.floor(math.log10(value))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= value)


def page_controls(initial: Settings, model: bool = False) -> list[dict[str, Any]]:
    """:data:`CONTROLS` for a page starting at ``initial``: slider ranges that reach twice
    its lengths, the length boxes marked as taking "%", and no Kajiya–Kay on a model (its
    direction field is in texture space)."""
    values = initial.values()
    groups = []
    for group, controls in CONTROLS:
        out = []
        for c in controls:
            c = dict(c)
            value = values[c["name"]]
            if c["name"] in _WIDENED and isinstance(value, (int, float)) and value > 0:
                c["max"] = max(c["max"], _nice_above(2.0 * float(value)))
            if c["name"] in LENGTHS:
                c["relative"] = True
            if c["name"] == "specular" and model:
                c["choices"] = [v for v in c["choices"] if v != "kajiya-kay"]
            out.append(c)
        groups.append({"group": group, "controls": out})
    return groups


def _bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} = {value!r} is out of range: must be true or false")
    return value


@dataclass(frozen=True)
class Settings:
    """Everything one frame depends on that the page can change (all checked)."""

    ssao: SSAOParams = field(default_factory=SSAOParams)
    """SSAO parameters; lengths in texture pixels (texels on a model)."""
    phong: PhongComposite = field(default_factory=PhongComposite)
    """Shading; ``light_dir`` in view space (x right, y down, −z toward the viewer)."""
    sigma: float = 2.0
    invert: bool = False
    normalize: bool = False
    edge: Edge = "clamp"
    yaw: float = 0.0
    """Model camera: degrees about the world up axis."""
    pitch: float = 0.0
    """Model camera: degrees above the model's equator, −85 .. 85."""
    zoom: float = 1.0
    """Model camera: factor of the default framing, 0.3 .. 3."""
    display: str = "composite"
    """What the page shows (one of :data:`DISPLAYS`)."""
    texture: tuple[int, int] | None = None
    """(width, height) of the texture that "2.3%" lengths are of: they are kept in its
    pixels, which the page shows (None: kept relative)."""

    def __post_init__(self) -> None:
        o = "view"
        if self.texture is not None:
            w, h = self.texture
            pixels: dict[str, Any] = {k: v.pixels(w, h) for k in LENGTHS
                      if isinstance(v := getattr(self.ssao, k), Length)}
            if pixels:
                object.__setattr__(self, "ssao", replace(self.ssao, **pixels))
        object.__setattr__(self, "sigma", check_sigma(o, "sigma", self.sigma))
        object.__setattr__(self, "invert", _bool(f"{o}.invert", self.invert))
        object.__setattr__(self, "normalize", _bool(f"{o}.normalize", self.normalize))
        check_choice(o, "edge", self.edge, EDGES)
        object.__setattr__(self, "yaw", check_real(o, "yaw", self.yaw))
        object.__setattr__(self, "pitch", check_real(o, "pitch", self.pitch, lo=-MAX_PITCH,
                                                     hi=MAX_PITCH))
        object.__setattr__(self, "zoom", check_real(o, "zoom", self.zoom, lo=ZOOM_RANGE[0],
                                                    hi=ZOOM_RANGE[1]))
        check_choice(o, "display", self.display, DISPLAYS)

    def values(self) -> dict[str, Any]:
        """The flat ``{control: value}`` the page shows."""
        flat: dict[str, Any] = {name: getattr(self.ssao, name) for name in _SSAO_FIELDS}
        flat.update({name: getattr(self.phong, name) for name in _PHONG_FIELDS[:-1]})
        flat["light"] = list(self.phong.light_dir)
        flat.update({f.name: getattr(self, f.name) for f in fields(self)
                     if f.name not in ("ssao", "phong", "texture")})
        return flat

    def apply(self, changes: object) -> Settings:
        """These settings with ``changes`` (``{control: value}``), checked; raises
        ``ValueError`` / :class:`~furao.FuraoError` naming the refused value."""
        if not isinstance(changes, dict):
            raise FuraoError(f"params must be an object of control: value, got "
                             f"{type(changes).__name__}")
        known = set(_SSAO_FIELDS) | set(_PHONG_FIELDS) | set(_TEXTURE_FIELDS) \
            | set(_CAMERA_FIELDS) | {"display"}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise FuraoError(f"unknown control(s) {', '.join(map(repr, unknown))}")
        ssao = {k: v for k, v in changes.items() if k in _SSAO_FIELDS}
        phong = {("light_dir" if k == "light" else k): v for k, v in changes.items()
                 if k in _PHONG_FIELDS}
        rest = {k: v for k, v in changes.items() if k not in _SSAO_FIELDS + _PHONG_FIELDS}
        return replace(self, ssao=replace(self.ssao, **ssao) if ssao else self.ssao,
                       phong=replace(self.phong, **phong) if phong else self.phong, **rest)


def camera_direction(yaw: float, pitch: float) -> tuple[float, float, float]:
    """Unit world direction from the model's centre toward the eye (y up; yaw 0, pitch 0
    looks from +z)."""
    y, p = math.radians(yaw), math.radians(pitch)
    return (math.sin(y) * math.cos(p), math.sin(p), math.cos(y) * math.cos(p))


def pitch_of(direction: tuple[float, float, float]) -> float:
    """The pitch (degrees) of a camera direction, for the default framing of a model."""
    x, y, z = direction
    return math.degrees(math.atan2(y, math.hypot(x, z)))

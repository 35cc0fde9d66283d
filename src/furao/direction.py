"""Fur direction: estimate it from the photo, edit it, encode it as a flow map.

The direction field is an (H, W, 2) float array: channel 0 the strand angle θ in radians,
[0, π) (a strand has no sign: θ and θ + π are the same strand), measured counter-clockwise
on screen from the +x axis (to the right), so the strand's on-screen unit vector is
(cos θ, sin θ) with y up, i.e. (cos θ, −sin θ) in pixel rows (y down). Channel 1 is the
confidence in [0, 1].

**Estimate** (every backend): the structure tensor of L*. L* is smoothed by a Gaussian of
``derivative_sigma`` px, differentiated by Scharr's 3×3 gradient (the central difference
along the axis, smoothed by (3, 10, 3)/16 across it; gx = ∂L*/∂x, gy = −∂L*/∂row, y up),
and the products J = (gx², gx·gy, gy²) are smoothed by a Gaussian of ``sigma`` px (both
through the backend's separable blur). The strand runs along the eigenvector of least
change: θ = ½·atan2(2·Jxy, Jxx − Jyy) + π/2 (mod π), and the confidence is the coherence
(λ1 − λ2)/(λ1 + λ2) = √((Jxx − Jyy)² + 4·Jxy²)/(Jxx + Jyy), 0 where the trace is below
:data:`FLAT_TRACE` (a flat patch has no direction).

**Edit** (host, float64, in this order): a global ``rotation`` (degrees, counter-clockwise),
a user flow map blended in with weight ``flow_weight`` where it gives a direction, then the
comb strokes. A blend with weight w turns the direction by w times the shorter arc between
the two strands (measured on the doubled angle 2θ, where θ and θ + π coincide; counter-
clockwise where they are exactly 90° apart), so it passes through the directions in between.

**Flow map** (PNG): the usual 2-D flow-map encoding of hair, fur and flow shaders, the
tangent-space direction in red and green remapped from [−1, 1] to [0, 1], x to the right and
y up (OpenGL / tangent space; invert green for a tool that expects y down):
R = ½ + ½·cos θ, G = ½ + ½·sin θ; blue holds the confidence. Since θ ∈ [0, π), G >= ½ (the
vector points up the image); a flow map that points down reads as the same strand.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .params import EDGES, check_choice, check_real, check_sigma
from .sampling import gaussian_weights
from .validation import FuraoError, as_image, check_finite, first_bad_index

if TYPE_CHECKING:
    from .backends.base import Backend, DeviceArray

#: Smallest structure-tensor trace (L*² per px²) that has a direction; below it θ = π/2 and
#: the confidence is 0.
FLAT_TRACE = 1e-6
#: Largest smoothing σ of the estimate, pixels.
MAX_DIRECTION_SIGMA = 256.0
#: A flow-map pixel gives a direction where its (R, G) vector is at least this long.
FLOW_MIN_LENGTH = 0.05


@dataclass(frozen=True)
class Comb:
    """One comb stroke: the fur along ``points`` is laid along the stroke (or ``angle``).

    ``points`` are pixel coordinates (x right, y down, pixel centres at +0.5), at least one.
    Within ``radius`` px of the polyline the direction is blended toward the stroke's with
    weight ``strength``·(1 − (d/radius)²)² (smooth, 0 at the radius).
    """

    points: Sequence[tuple[float, float]]
    """Kept as a tuple of (x, y) float pairs."""
    radius: float = 24.0
    """Reach of the stroke, pixels, > 0."""
    angle: float | None = None
    """Direction in degrees (counter-clockwise on screen); None: along each stroke segment."""
    strength: float = 1.0
    """Blend weight at the stroke itself, 0 .. 1."""

    def __post_init__(self) -> None:
        o = "Comb"
        try:
            pts = np.asarray(self.points, dtype=np.float64)
        except (TypeError, ValueError):
            raise FuraoError(f"{o}.points = {self.points!r} must be a sequence of (x, y) "
                             "pairs") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1 or \
                not np.all(np.isfinite(pts)):
            raise FuraoError(f"{o}.points = {self.points!r} must be one or more finite "
                             "(x, y) pairs")
        # a repeated point adds a segment of no length, which has no direction
        pts = pts[np.r_[True, np.any(np.diff(pts, axis=0) != 0.0, axis=1)]]
        if pts.shape[0] == 1 and self.angle is None:
            raise FuraoError(f"{o}: a single-point stroke needs an angle (a stroke whose "
                             "points are all one point is a single point)")
        object.__setattr__(self, "points", tuple((float(x), float(y)) for x, y in pts))
        object.__setattr__(self, "radius", check_real(o, "radius", self.radius, lo=0.0,
                                                      lo_open=True))
        if self.angle is not None:
            object.__setattr__(self, "angle", check_real(o, "angle", self.angle))
        object.__setattr__(self, "strength", check_real(o, "strength", self.strength,
                                                        lo=0.0, hi=1.0))


@dataclass(frozen=True, eq=False)
class DirectionOptions:
    """How the direction field is estimated and edited (see the module docstring).

    Compared and hashed by value, a flow map by its pixels (kept as a read-only copy)."""

    sigma: float = 2.0
    """Integration scale: Gaussian σ of the tensor smoothing, pixels, 0 .. 256 (about the
    strand width; scale both with the image)."""
    derivative_sigma: float = 0.5
    """Gaussian σ of L* before differentiation, pixels, 0 .. 256."""
    rotation: float = 0.0
    """Global rotation, degrees, counter-clockwise on screen."""
    flow_map: np.ndarray | str | os.PathLike[str] | None = None
    """A user flow map: an (H, W, 2..4) image (uint8, uint16 or float in [0, 1]; R, G the
    direction, a 4th channel alpha, which scales its weight) or a path."""
    flow_weight: float = 1.0
    """Blend weight of the flow map where it gives a direction, 0 .. 1 (1 replaces)."""
    combs: tuple[Comb, ...] = ()
    """Comb strokes, applied in order after the flow map."""

    def __post_init__(self) -> None:
        o = "DirectionOptions"
        for name in ("sigma", "derivative_sigma"):
            object.__setattr__(self, name, check_sigma(o, name, getattr(self, name),
                                                       hi=MAX_DIRECTION_SIGMA))
        object.__setattr__(self, "rotation", check_real(o, "rotation", self.rotation))
        object.__setattr__(self, "flow_weight", check_real(o, "flow_weight", self.flow_weight,
                                                           lo=0.0, hi=1.0))
        combs = self.combs
        if isinstance(combs, Comb):  # one stroke
            combs = (combs,)
        if not isinstance(combs, (tuple, list)) or not all(isinstance(c, Comb) for c in combs):
            raise FuraoError(f"{o}.combs must hold furao.direction.Comb strokes")
        object.__setattr__(self, "combs", tuple(combs))
        if isinstance(self.flow_map, (str, os.PathLike)):
            from .io import read_image

            try:
                object.__setattr__(self, "flow_map", read_image(self.flow_map))
            except FuraoError as exc:
                raise FuraoError(f"the flow map: {exc}") from None
        if self.flow_map is not None:
            flow = np.array(check_flow_map(self.flow_map))  # its own: compared by its pixels
            flow.setflags(write=False)
            object.__setattr__(self, "flow_map", flow)

    @functools.cached_property
    def _key(self) -> tuple[object, ...]:
        flow = self.flow_map
        assert flow is None or isinstance(flow, np.ndarray)  # a path was read
        pixels = None if flow is None else (
            str(flow.dtype), flow.shape,
            hashlib.sha256(np.ascontiguousarray(flow).tobytes()).hexdigest())
        return (self.sigma, self.derivative_sigma, self.rotation, pixels, self.flow_weight,
                self.combs)

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_key"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if isinstance(self.flow_map, np.ndarray) and self.flow_map.flags.writeable:
            self.flow_map.setflags(write=False)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DirectionOptions):
            return NotImplemented
        return self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    @property
    def edits(self) -> bool:
        """Whether any edit applies (else the estimate is used as it is)."""
        return bool(self.rotation % 180.0 or self.combs
                    or (self.flow_map is not None and self.flow_weight > 0.0))


# -- the NumPy reference of the two estimate kernels ---------------------------------------


#: Scharr's gradient: the central difference (f[+1] − f[−1])/2 along one axis, smoothed by
#: (3, 10, 3)/16 across it, so that the x and y derivatives of a fine pattern shrink alike
#: (plain central differences pull the angle of 4-px stripes 7° toward a diagonal).
SCHARR_CENTRE, SCHARR_SIDE = 10.0 / 32.0, 3.0 / 32.0


def structure_products(plane: np.ndarray, edge: str) -> tuple[np.ndarray, ...]:
    """(gx², gx·gy, gy²) of an (H, W) plane by Scharr's 3×3 gradient, y up."""
    h, w = plane.shape
    xs, ys = np.arange(w), np.arange(h)
    if edge == "clamp":
        xp, xm = np.minimum(xs + 1, w - 1), np.maximum(xs - 1, 0)
        yp, ym = np.minimum(ys + 1, h - 1), np.maximum(ys - 1, 0)
    else:
        xp, xm, yp, ym = (xs + 1) % w, (xs - 1) % w, (ys + 1) % h, (ys - 1) % h
    centre, side = plane.dtype.type(SCHARR_CENTRE), plane.dtype.type(SCHARR_SIDE)
    dx = plane[:, xp] - plane[:, xm]
    dy = plane[ym, :] - plane[yp, :]  # y up
    gx = dx * centre + (dx[ym, :] + dx[yp, :]) * side
    gy = dy * centre + (dy[:, xm] + dy[:, xp]) * side
    return gx * gx, gx * gy, gy * gy


def orientation(jxx: np.ndarray, jxy: np.ndarray, jyy: np.ndarray) -> np.ndarray:
    """Smoothed tensor → (H, W, 2) of (θ in [0, π), coherence in [0, 1])."""
    dt = jxx.dtype.type
    diff = jxx - jyy
    trace = jxx + jyy
    root = np.sqrt(diff * diff + dt(4.0) * jxy * jxy)
    theta = dt(0.5) * np.arctan2(dt(2.0) * jxy, diff) + dt(math.pi / 2)
    theta = np.where(theta >= dt(math.pi), theta - dt(math.pi), theta)
    flat = trace <= dt(FLAT_TRACE)
    coherence = np.where(flat, dt(0.0), np.clip(root / np.where(flat, dt(1.0), trace), 0, 1))
    theta = np.where(flat, dt(math.pi / 2), theta)
    return np.stack([theta, coherence], axis=-1).astype(jxx.dtype, copy=False)


# -- estimate on a backend, edit on the host -------------------------------------------------


def estimate_on(be: Backend, lstar: DeviceArray, options: DirectionOptions,
                edge: str) -> DeviceArray:
    """The unedited field (H, W, 2) of a device L* plane, on ``be``'s device."""
    impl = be.impl
    if options.derivative_sigma > 0.0:
        lstar = impl.blur(lstar, gaussian_weights(options.derivative_sigma), edge)
    products = impl.structure_products(lstar, edge)
    if options.sigma > 0.0:
        taps = gaussian_weights(options.sigma)
        products = tuple(impl.blur(p, taps, edge) for p in products)
    return impl.orientation(*products)


def field_on(be: Backend, lstar: DeviceArray, options: DirectionOptions,
             edge: str) -> DeviceArray:
    """The edited field on ``be``'s device (edits run on the host, see :func:`edit`)."""
    raw = estimate_on(be, lstar, options, edge)
    if not options.edits:
        return raw
    edited = edit(be.impl.to_numpy(raw), options).astype(be.dtype)
    # float32(π) is above π: angles just below it would round up out of [0, π)
    below_pi = np.nextafter(be.dtype.type(math.pi), be.dtype.type(0.0))
    edited[..., 0] = np.minimum(edited[..., 0], below_pi)
    return be.impl.to_device(edited)


def estimate(image: object, options: DirectionOptions | None = None, *,
             backend: str | Backend | None = "numpy", precision: str = "float32",
             edge: str = "clamp", linear: bool = False) -> np.ndarray:
    """The (edited) direction field (H, W, 2) of an image, on ``backend``."""
    from . import backends
    from .backends.base import Backend as _Backend

    options = DirectionOptions() if options is None else options
    if not isinstance(options, DirectionOptions):
        raise FuraoError(f"options must be furao.DirectionOptions, got "
                         f"{type(options).__name__}")
    check_choice("estimate", "edge", edge, EDGES)
    be = backend if isinstance(backend, _Backend) else backends.get(backend, precision)
    lstar = be.lstar(image, linear=linear, to_numpy=False)
    return be.impl.to_numpy(field_on(be, lstar, options, edge))


#: Doubled-angle differences this close to −π count as a 90° tie (radians).
TIE_TOLERANCE = 1e-9


def _axial(theta: np.ndarray) -> np.ndarray:
    """Angles reduced to [0, π) (``np.mod`` of a tiny negative angle rounds to π itself)."""
    theta = np.mod(theta, math.pi)
    return np.where(theta >= math.pi, theta - math.pi, theta)


def _blend(field: np.ndarray, theta: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Turn the field toward angle ``theta`` by the fraction ``weight`` in [0, 1] of the
    shorter arc between the two strands (the doubled angles' arc), counter-clockwise where
    they are exactly 90° apart: a blend passes through the directions in between, so combing
    across the fur bends it instead of snapping at half weight."""
    doubled = np.mod(2.0 * (theta - field[..., 0]) + math.pi, 2.0 * math.pi) - math.pi
    # a tie turns counter-clockwise: directions 90° apart written in degrees differ by π only
    # to rounding, either way
    doubled = np.where(doubled <= -math.pi + TIE_TOLERANCE, math.pi, doubled)
    out = field.copy()
    out[..., 0] = np.where(weight > 0.0, _axial(field[..., 0] + 0.5 * weight * doubled),
                           field[..., 0])
    out[..., 1] = (1.0 - weight) * field[..., 1] + weight
    return out


def flow_to_field(flow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A flow map (H, W, C >= 2: R, G the direction; a 4th channel is alpha) → (θ, weight):
    weight 0 where it gives no direction (and × alpha)."""
    return _flow_angles(check_flow_map(flow))


def _flow_angles(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`flow_to_field` of a map :func:`check_flow_map` has checked."""
    scale = {"uint8": 255.0, "uint16": 65535.0}.get(img.dtype.name, 1.0)
    rgba = img.astype(np.float64) / scale
    x, y = 2.0 * rgba[..., 0] - 1.0, 2.0 * rgba[..., 1] - 1.0
    theta = _axial(np.arctan2(y, x))
    weight = (np.hypot(x, y) >= FLOW_MIN_LENGTH).astype(np.float64)
    if rgba.shape[2] == 4:  # two channels are R, G: a direction needs both
        weight *= np.clip(rgba[..., 3], 0.0, 1.0)
    return theta, weight


def check_flow_map(flow: object) -> np.ndarray:
    """A flow map checked as given: (H, W, C), C = 2 (R, G), 3 (R, G, B) or 4 (alpha last),
    uint8, uint16 or float in [0, 1] (a float map in 0 .. 255 would read as other angles),
    finite; one-line errors name what is wrong."""
    name = "the flow map"
    try:
        a = np.asarray(flow)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is a bad input
        raise FuraoError(f"{name} is not an array: {exc}") from None
    if a.dtype.kind == "f":
        check_finite(name, a)
        out = (a < 0.0) | (a > 1.0)
        if out.any():
            raise FuraoError(f"{name} has {int(out.sum())} value(s) outside [0, 1]; the first "
                             f"is at index {first_bad_index(out)}: give floats in [0, 1], or "
                             "uint8 / uint16")
    if a.ndim != 3 or not 2 <= a.shape[2] <= 4:
        raise FuraoError(f"{name} must be H×W×C with C = 2 (R, G), 3 (R, G, B) or 4 (alpha "
                         f"last), got shape {a.shape}")
    return as_image(a, name=name)


def field_to_flow(field: np.ndarray) -> np.ndarray:
    """Direction field (H, W, 2) → flow map (H, W, 3) float in [0, 1] (R, G: direction,
    B: confidence; see the module docstring)."""
    f = _as_field(field)
    theta = f[..., 0]
    return np.clip(np.stack([0.5 + 0.5 * np.cos(theta), 0.5 + 0.5 * np.sin(theta),
                             f[..., 1]], axis=-1), 0.0, 1.0)


def _as_field(field: np.ndarray) -> np.ndarray:
    """A direction field (H, W, 2) as a float64 copy; one-line errors for its shape and for
    NaN or ±Inf."""
    out = np.array(field, dtype=np.float64)
    if out.ndim != 3 or out.shape[2] != 2:
        raise FuraoError(f"a direction field must be H×W×2, got shape {out.shape}")
    check_finite("the direction field", out)
    return out


def _stroke(comb: Comb, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(θ, weight) of one comb stroke over an (H, W) grid. Each segment is measured over the
    pixels within ``radius`` of its bounding box only (the weight is 0 beyond), so a stroke
    of many short segments costs about its area, not segments × pixels."""
    h, w = shape
    pts = np.asarray(comb.points, dtype=np.float64)
    best = np.full(shape, np.inf)
    theta = np.zeros(shape)
    segments = list(zip(pts[:-1], pts[1:], strict=True)) or [(pts[0], pts[0])]
    for a, b in segments:
        # pixel centres (x + 0.5, y + 0.5) within the radius of the segment's box
        x0, x1 = (int(np.clip(v, 0, w)) for v in (math.floor(min(a[0], b[0]) - comb.radius),
                                                   math.ceil(max(a[0], b[0]) + comb.radius)))
        y0, y1 = (int(np.clip(v, 0, h)) for v in (math.floor(min(a[1], b[1]) - comb.radius),
                                                   math.ceil(max(a[1], b[1]) + comb.radius)))
        if x0 >= x1 or y0 >= y1:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float64) + 0.5
        d = b - a
        length2 = float(d @ d)
        t = np.clip(((xs - a[0]) * d[0] + (ys - a[1]) * d[1]) / max(length2, 1e-12), 0, 1)
        dist = np.hypot(xs - (a[0] + t * d[0]), ys - (a[1] + t * d[1]))
        box = (slice(y0, y1), slice(x0, x1))
        closer = dist < best[box]
        best[box] = np.where(closer, dist, best[box])
        # screen angle counter-clockwise: y up is −(row direction)
        seg = math.atan2(-d[1], d[0]) if length2 > 0 else 0.0
        theta[box] = np.where(closer, seg, theta[box])
    if comb.angle is not None:
        theta = np.full(shape, math.radians(comb.angle))
    falloff = np.clip(1.0 - (best / comb.radius) ** 2, 0.0, 1.0) ** 2
    return _axial(theta), comb.strength * falloff


def edit(field: np.ndarray, options: DirectionOptions) -> np.ndarray:
    """Apply rotation, flow map and comb strokes to a field (H, W, 2) → float64 (H, W, 2)."""
    out = _as_field(field)
    if options.rotation % 180.0:
        out[..., 0] = _axial(out[..., 0] + math.radians(options.rotation))
    if options.flow_map is not None and options.flow_weight > 0.0:
        flow = np.asarray(options.flow_map)
        if flow.shape[:2] != out.shape[:2]:
            raise FuraoError(f"the flow map is {flow.shape[1]}×{flow.shape[0]} but the "
                             f"texture is {out.shape[1]}×{out.shape[0]}")
        theta, weight = _flow_angles(flow)  # checked when the options were made
        out = _blend(out, theta, options.flow_weight * weight)
    for comb in options.combs:
        theta, weight = _stroke(comb, out.shape[:2])
        out = _blend(out, theta, weight)
    return out


def angular_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel angle between two axial directions (radians), in [0, π/2]."""
    d = np.mod(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64), math.pi)
    return np.minimum(d, math.pi - d)


def combs_from(strokes: Sequence[Any]) -> tuple[Comb, ...]:
    """Comb strokes from dicts (``{"points": [[x, y], …], "radius": r, …}``) or Combs."""
    out = []
    for s in strokes:
        if isinstance(s, Comb):
            out.append(s)
        elif isinstance(s, dict):
            try:
                out.append(Comb(**s))
            except TypeError as exc:
                raise FuraoError(f"bad comb stroke {s!r}: {exc}") from None
        else:
            raise FuraoError(f"a comb stroke must be a dict or a Comb, got {type(s).__name__}")
    return tuple(out)


def parse_comb(text: str) -> Comb:
    """A comb stroke from the command line: ``"X,Y X,Y … r=RADIUS [a=DEG] [s=STRENGTH]"``."""
    points: list[tuple[float, float]] = []
    keys: dict[str, float] = {}
    names = {"r": "radius", "a": "angle", "s": "strength"}
    try:
        for token in text.replace(";", " ").split():
            if "=" in token:
                key, value = token.split("=", 1)
                if key not in names:
                    raise ValueError(f"unknown key {key!r} (use r=, a=, s=)")
                if names[key] in keys:
                    raise ValueError(f"{key}= is given twice")
                keys[names[key]] = float(value)
            else:
                parts = token.split(",")
                if len(parts) != 2:
                    raise ValueError(f"point {token!r} is not X,Y")
                points.append((float(parts[0]), float(parts[1])))
    except ValueError as exc:
        raise FuraoError(f"bad comb stroke {text!r}: {exc}; write 'X,Y X,Y … r=R [a=DEG] "
                         "[s=S]'") from None
    return Comb(points=tuple(points), **keys)


def add_arguments(parser: Any) -> None:
    """The render command's "direction and strands" options."""
    from .io import user_path

    d = DirectionOptions()
    g = parser.add_argument_group("fur direction, strand shading, de-shading")
    g.add_argument("--deshade", choices=("blur", "retinex"), default="blur",
                   help="albedo de-shading: the paper's blur or multi-scale Retinex "
                   "[%(default)s]")
    g.add_argument("--deshade-height", action="store_true",
                   help="with --deshade retinex, take the height from the de-shaded L* too")
    g.add_argument("--illumination-sigma", type=float, default=8.0,
                   help="Retinex illumination scale, px [%(default)s]")
    g.add_argument("--specular", choices=("phong", "kajiya-kay"), default="phong",
                   help="highlight model; kajiya-kay follows the fur direction [%(default)s]")
    g.add_argument("--direction-sigma", type=float, default=d.sigma,
                   help="structure-tensor integration σ, px [%(default)s]")
    g.add_argument("--direction-derivative-sigma", type=float, default=d.derivative_sigma,
                   help="L* smoothing before the gradient, px [%(default)s]")
    g.add_argument("--rotate", type=float, default=0.0, metavar="DEG",
                   help="rotate the fur direction counter-clockwise [%(default)s]")
    g.add_argument("--flow-map", metavar="PNG", type=user_path,
                   help="a flow map (R, G = direction, y up) that replaces the estimate where "
                   "it gives one")
    g.add_argument("--flow-weight", type=float, default=1.0,
                   help="blend weight of --flow-map, 0..1 [%(default)s]")
    g.add_argument("--comb", action="append", default=[], metavar="STROKE",
                   help="comb stroke 'X,Y X,Y … r=RADIUS [a=DEG] [s=STRENGTH]' (repeatable)")


def options_from(args: Any) -> DirectionOptions:
    """DirectionOptions from the parsed render options."""
    return DirectionOptions(sigma=args.direction_sigma,
                            derivative_sigma=args.direction_derivative_sigma,
                            rotation=args.rotate, flow_map=args.flow_map,
                            flow_weight=args.flow_weight,
                            combs=tuple(parse_comb(c) for c in args.comb))

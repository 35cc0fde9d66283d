"""Look-at perspective camera: world → view rotation, pinhole intrinsics, per-pixel rays.

World space is right-handed with y up. View space is SPEC stage 4's: x right, y down, the
camera looks along +z (depth z > 0 grows away from it). Pixel (x, y) has its centre at
(x + 0.5, y + 0.5); its ray has the view direction ((x + 0.5 − cx)/fx, (y + 0.5 − cy)/fy, 1),
so the ray parameter along that (unnormalised) direction is the view depth itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Camera, check_int, check_real, check_vector
from ..validation import FuraoError

#: Largest frame side, pixels.
MAX_SIDE = 16384


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class LookAtCamera:
    """A pinhole camera at ``eye`` looking at ``target``, vertical field of view ``fov_y``.

    Pixels are square: fy = (height / 2) / tan(fov_y / 2), fx = fy, principal point at the
    frame centre.
    """

    eye: tuple[float, float, float] = (0.0, 0.0, 3.0)
    """Camera position, world units."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point the camera looks at, world units (≠ eye)."""
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """World direction that appears up on screen (not parallel to the view direction)."""
    fov_y: float = 40.0
    """Vertical field of view, degrees, in (0, 179]."""
    width: int = 960
    """Frame width, pixels, 1 .. 16384."""
    height: int = 540
    """Frame height, pixels, 1 .. 16384."""

    def __post_init__(self) -> None:
        o = "LookAtCamera"
        eye = check_vector(o, "eye", self.eye)
        target = check_vector(o, "target", self.target)
        up = check_vector(o, "up", self.up, unit=True)
        object.__setattr__(self, "eye", eye)
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "up", up)
        object.__setattr__(self, "fov_y", check_real(o, "fov_y", self.fov_y, lo=0.0, hi=179.0,
                                                     lo_open=True))
        object.__setattr__(self, "width", check_int(o, "width", self.width, lo=1, hi=MAX_SIDE))
        object.__setattr__(self, "height", check_int(o, "height", self.height, lo=1,
                                                     hi=MAX_SIDE))
        forward = np.subtract(target, eye)
        if np.linalg.norm(forward) < 1e-12:
            raise FuraoError("LookAtCamera: eye and target coincide")
        if np.linalg.norm(np.cross(_unit(forward), up)) < 1e-6:
            raise FuraoError("LookAtCamera: up is parallel to the view direction")

    # -- geometry -----------------------------------------------------------------------

    @property
    def rotation(self) -> np.ndarray:
        """3×3 float64 world → view rotation; its rows are the view x (right), y (down) and
        z (forward) axes in world coordinates."""
        forward = _unit(np.subtract(self.target, self.eye))
        right = _unit(np.cross(forward, self.up))
        down = np.cross(forward, right)
        return np.stack([right, down, forward])

    @property
    def view_matrix(self) -> np.ndarray:
        """4×4 float64 world → view transform (rotation, then −R·eye)."""
        m = np.eye(4)
        r = self.rotation
        m[:3, :3] = r
        m[:3, 3] = -r @ np.asarray(self.eye)
        return m

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_y) / 2.0)

    @property
    def camera(self) -> Camera:
        """The furao :class:`~furao.params.Camera` (perspective intrinsics) of this frame."""
        f = self.fy
        return Camera.perspective(fx=f, fy=f, cx=0.5 * self.width, cy=0.5 * self.height)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the frame."""
        return self.height, self.width

    def view_directions(self) -> np.ndarray:
        """(H, W, 3) float64 view-space ray directions with z = 1 (not unit length)."""
        cam = self.camera
        xs = (np.arange(self.width) + 0.5 - cam.cx) / cam.fx
        ys = (np.arange(self.height) + 0.5 - cam.cy) / cam.fy
        d = np.empty((self.height, self.width, 3))
        d[..., 0] = xs[None, :]
        d[..., 1] = ys[:, None]
        d[..., 2] = 1.0
        return d

    def to_view(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) → view space."""
        return (np.asarray(points, dtype=np.float64) - np.asarray(self.eye)) @ self.rotation.T

    def with_size(self, width: int, height: int) -> LookAtCamera:
        """The same pose and field of view at another resolution."""
        return LookAtCamera(self.eye, self.target, self.up, self.fov_y, width, height)

    def orbit(self, angle: float) -> LookAtCamera:
        """The camera turned by ``angle`` radians about ``up`` through ``target``."""
        rot = rotation_about(self.up, angle)
        eye = rot @ (np.subtract(self.eye, self.target)) + np.asarray(self.target)
        return LookAtCamera(tuple(eye), self.target, self.up, self.fov_y, self.width, self.height)

    @classmethod
    def framing(cls, center: np.ndarray | tuple[float, float, float], radius: float, *,
                width: int = 960, height: int = 540, fov_y: float = 40.0,
                direction: tuple[float, float, float] = (0.0, 0.35, 1.0),
                fill: float = 0.85) -> LookAtCamera:
        """A camera looking at a bounding sphere (``center``, ``radius``) from ``direction``,
        far enough that the sphere spans ``fill`` of the frame's shorter side."""
        o = "LookAtCamera.framing"
        fill = check_real(o, "fill", fill, lo=0.0, lo_open=True)
        radius = check_real(o, "radius", radius, lo=0.0, lo_open=True)
        fov_y = check_real(o, "fov_y", fov_y, lo=0.0, hi=179.0, lo_open=True)
        width = check_int(o, "width", width, lo=1, hi=MAX_SIDE)
        height = check_int(o, "height", height, lo=1, hi=MAX_SIDE)
        half = math.radians(fov_y) / 2.0
        if width < height:
            half = math.atan(math.tan(half) * width / height)
        # the sphere's silhouette half-angle asin(r/d) should be `fill` of the half field
        distance = radius / math.sin(min(half * fill, math.pi / 2 - 1e-6))
        d = _unit(np.asarray(check_vector("LookAtCamera.framing", "direction", direction)))
        c = np.asarray(check_vector(o, "center", center), dtype=np.float64)
        # straight from above (below), the world's up is the view axis: the screen's up is
        # then −z (+z), the back of the model, as in a modelling tool's top view
        up = (0.0, 1.0, 0.0) if abs(d[1]) < 1.0 - 1e-9 else (0.0, 0.0, -1.0 if d[1] > 0 else 1.0)
        eye = c + d * distance
        if np.linalg.norm(eye - c) < 1e-12 * max(1.0, float(np.linalg.norm(c))):
            raise FuraoError(f"LookAtCamera.framing: a model of radius {radius:.3g} at "
                             f"{tuple(float(x) for x in c)} is too small to frame in float64: "
                             "scale it up")
        return cls(tuple(eye), tuple(c), up, fov_y, width, height)


def rotation_about(axis: tuple[float, float, float] | np.ndarray, angle: float) -> np.ndarray:
    """3×3 float64 right-handed rotation by ``angle`` radians about the unit ``axis``."""
    k = _unit(np.asarray(axis, dtype=np.float64))
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' (or 'W×H') → (width, height), each 1 .. 16384."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise FuraoError(f"size {text!r} is not WxH (e.g. 1920x1080)") from None
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise FuraoError(f"size {text!r} is out of range: each side must be 1 .. {MAX_SIDE}")
    return w, h

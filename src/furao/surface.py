"""The surface SSAO sees (SPEC stage 4): screen-space depth, normals, mask and camera.

A *view* turns the texture-space height map into a :class:`Surface`. :class:`TextureView` is
the paper's flat textured plane; :mod:`furao.scene` provides views of 3D models. A view also
says how to bring a texture-space map (the albedo) to screen space.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Protocol

from .backends.base import Backend, DeviceArray, z0_for
from .params import Camera, SSAOParams


@dataclass
class Surface:
    """Screen-space buffers of one frame, as device arrays of one backend."""

    depth: DeviceArray
    """View depth z > 0 (H, W)."""
    normals: DeviceArray
    """Unit view-space normals facing the camera (H, W, 3)."""
    mask: DeviceArray | None
    """uint8 (H, W), 1 = no surface; None when every pixel is covered."""
    camera: Camera
    edge: str
    """Addressing for every sampling of these buffers ("clamp" or "wrap")."""
    to_screen: Callable[[DeviceArray], DeviceArray] | None = None
    """Texture-space (Ht, Wt, C) map → screen space (H, W, C); None when they coincide."""


class View(Protocol):
    """Makes the screen-space surface of a frame from the texture-space height.

    A view may also define ``replay_structure(backend) -> Hashable | None``: what its
    launches on ``backend`` bake in beyond the texture and the parameters, or None when its
    frames must not be recorded and replayed (:mod:`furao.replay`). A view without it is
    never replayed. A view whose frame is not the texture's size has ``shape``, its
    (height, width) in pixels, which ``render`` checks against the pixel limit.
    """

    @property
    def label(self) -> str:
        """What the plan prints for the view (read-only: views are frozen dataclasses)."""
        ...

    def surface(self, backend: Backend, height: DeviceArray, texture_mask: DeviceArray | None,
                params: SSAOParams, edge: str) -> Surface:
        ...


@dataclass(frozen=True)
class TextureView:
    """The flat textured plane seen head-on (orthographic, pixel size 1: lengths in pixels).

    Depth is z0 − s·h with z0 = 1 + s, so the relief spans [1, 1 + s]; the normals are the
    height map's, by central differences under the texture's ``edge``.
    """

    label: str = "texture view (orthographic, 1 px)"

    def surface(self, backend: Backend, height: DeviceArray, texture_mask: DeviceArray | None,
                params: SSAOParams, edge: str) -> Surface:
        s = float(params.height_scale)
        depth, normals = backend.impl.texture_surface(height, height_scale=s, z0=z0_for(s),
                                                      edge=edge)
        return Surface(depth=depth, normals=normals, mask=texture_mask,
                       camera=Camera.orthographic(), edge=edge)

    def replay_structure(self, backend: Backend) -> Hashable | None:
        """The flat plane bakes in nothing beyond the texture's size and the parameters."""
        return "texture"


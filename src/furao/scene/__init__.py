"""3D scenes: the paper's fur on a model through a ray-cast G-buffer.

A :class:`Scene` is a :class:`Mesh` (procedural :func:`plane`, :func:`uv_sphere`,
:func:`torus`, or a file read by :func:`load_mesh`), a :class:`LookAtCamera` and a
:class:`DirectionalLight`. :func:`render_scene` renders a :class:`furao.HeightMap` on it with
any backend; :func:`render_turntable` renders a spin of the model, computing the texture-space
stages once. :class:`MeshView` is the :class:`furao.surface.View` underneath, and
:func:`raycast` the G-buffer (Warp BVH on CPU or CUDA, or NumPy for cross-checks).
"""

from __future__ import annotations

from .camera import LookAtCamera, parse_size, rotation_about
from .gbuffer import GBuffer, RayFrame, default_caster, raycast, raycast_numpy, raycast_warp
from .geometry import BUILTIN, Mesh, crease_normals, plane, smooth_normals, torus, uv_sphere
from .mesh import load_mesh, model
from .view import (
    DirectionalLight,
    MeshView,
    Scene,
    frame_seconds,
    iter_turntable,
    render_scene,
    render_turntable,
)

__all__ = [
    "BUILTIN",
    "DirectionalLight",
    "GBuffer",
    "LookAtCamera",
    "Mesh",
    "MeshView",
    "RayFrame",
    "Scene",
    "crease_normals",
    "default_caster",
    "frame_seconds",
    "iter_turntable",
    "load_mesh",
    "model",
    "parse_size",
    "plane",
    "raycast",
    "raycast_numpy",
    "raycast_warp",
    "render_scene",
    "render_turntable",
    "rotation_about",
    "smooth_normals",
    "torus",
    "uv_sphere",
]

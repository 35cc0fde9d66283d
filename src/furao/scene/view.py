"""Scenes: a mesh, a look-at camera and a directional light, seen through :class:`MeshView`.

:class:`MeshView` implements :class:`furao.surface.View`: it ray-casts (or takes) the frame's
G-buffer, samples the texture-space height at each pixel's uv with the backend's
``sample_uv`` (bilinear, wrap, ``uv_scale``), displaces the view depth with the backend's
``displace`` (depth − s·h·|n_z|, SPEC stage 4) and brings the albedo to screen space the same
way. Background pixels are masked, so SSAO and shading skip them.

Lengths: :func:`render_scene` takes :class:`~furao.SSAOParams` in *texels* — the units of the
texture view — and converts them to world units with the mesh's texel size
(:meth:`furao.scene.geometry.Mesh.texel_size`): radius, height scale and bias scale by it, and
so does the SAO intensity (SAO's sum scales as 1/R). The same parameters then give the same
look on a model as on the flat texture. :class:`MeshView` itself takes world units.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any, Literal, overload

import numpy as np

from ..backends import Backend
from ..backends import get as get_backend
from ..heightmap import HeightMap
from ..params import (
    PhongComposite,
    SSAOParams,
    check_flag,
    check_int,
    check_real,
    check_vector,
)
from ..pipeline import HostArray, RenderResult, render
from ..surface import Surface
from ..validation import FuraoError
from .camera import LookAtCamera, rotation_about
from .gbuffer import GBuffer, RayFrame, default_caster, raycast
from .geometry import Mesh
from .mesh import model

#: World up: the turntable spins the model about it.
UP = (0.0, 1.0, 0.0)
#: Default camera directions (from the model's centre toward the eye) by mesh name.
VIEW_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "default": (0.0, 0.35, 1.0), "torus": (0.0, 0.8, 1.0)}


def _to_backend(backend: Backend, array: Any, dtype: Any) -> Any:
    """A G-buffer array as a device array of ``backend`` (adopted without a copy when it is
    already that backend's own)."""
    impl = backend.impl
    if not isinstance(array, np.ndarray):
        native = impl.from_native(array)
        if native is not None:
            return native
        array = array.numpy()
    return impl.to_device(np.ascontiguousarray(array, dtype=dtype))


class MeshView:
    """The screen-space surface of a mesh seen by a perspective camera (world units).

    Give either ``mesh`` and ``frame`` (cast at each :meth:`surface` call by ``caster``;
    None picks :func:`~furao.scene.gbuffer.default_caster` for the backend), or a ready
    ``gbuffer`` (shared by every backend that shades it).
    """

    def __init__(self, mesh: Mesh | None = None, frame: RayFrame | None = None, *,
                 gbuffer: GBuffer | None = None, uv_scale: float = 1.0,
                 caster: str | None = None) -> None:
        if gbuffer is None and (mesh is None or frame is None):
            raise FuraoError("MeshView needs a mesh and a frame, or a gbuffer")
        self.mesh = mesh
        self.frame = frame
        self.gbuffer = gbuffer
        self.uv_scale = check_real("MeshView", "uv_scale", uv_scale, lo=0.0, lo_open=True)
        self.caster = caster
        self.last_gbuffer: GBuffer | None = gbuffer
        shape = gbuffer.shape if gbuffer is not None else (frame.height, frame.width)  # type: ignore[union-attr]
        self.shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        """The frame, (height, width) pixels (``render`` checks it against the pixel limit)."""
        name = mesh.name if mesh is not None else "G-buffer"
        how = "given G-buffer" if gbuffer is not None else \
            f"ray-cast by {caster or 'the backend caster'}"
        self.label = (f"mesh view ({name}, {shape[1]}×{shape[0]}, perspective, {how}, "
                      f"uv×{self.uv_scale:g}, background masked)")

    def cast(self, backend: Backend) -> GBuffer:
        """This frame's G-buffer (cast now unless one was given)."""
        if self.gbuffer is not None:
            return self.gbuffer
        assert self.mesh is not None and self.frame is not None
        caster = self.caster or default_caster(backend.name)
        gb = raycast(self.mesh, self.frame, caster)
        self.last_gbuffer = gb
        return gb

    def replay_structure(self, backend: Backend) -> Hashable | None:
        """The mesh, the camera frame, the uv scale and the caster, when the frame is cast on
        the backend's own Warp device (so every launch of the frame can be recorded); None
        for a given G-buffer or a cast on another device (its host work and uploads cannot
        be part of a device recording)."""
        if self.gbuffer is not None or self.mesh is None or self.frame is None:
            return None
        caster = self.caster or default_caster(backend.name)
        if caster != backend.name:
            return None
        fr = self.frame
        return ("mesh", self.mesh, tuple(np.asarray(fr.eye, dtype=np.float64).ravel()),
                tuple(np.asarray(fr.rotation, dtype=np.float64).ravel()), fr.camera,
                fr.height, fr.width, float(fr.far), self.uv_scale, caster)

    def surface(self, backend: Backend, height: Any, texture_mask: Any,
                params: SSAOParams, edge: str) -> Surface:
        """Depth (displaced), normals, mask and camera of the frame on ``backend``.

        The texture's alpha (``texture_mask``) does not cut holes in a model; ``edge`` is
        the texture's and does not apply to the screen buffers (clamped).
        """
        impl = backend.impl
        gb = self.cast(backend)
        mask_host = gb.mask if isinstance(gb.mask, np.ndarray) else None
        depth = _to_backend(backend, gb.depth, backend.dtype)
        normals = _to_backend(backend, gb.normals, backend.dtype)
        uv = _to_backend(backend, gb.uv, backend.dtype)
        mask = None if mask_host is not None and not mask_host.any() else \
            _to_backend(backend, gb.mask, np.uint8)
        ht, wt = height.shape[:2]
        h, w = gb.shape
        s = self.uv_scale
        h_screen = impl.sample_uv(height.reshape((ht, wt, 1)), uv, mask, uv_scale=s)
        displaced = impl.displace(depth, normals, h_screen.reshape((h, w)), mask,
                                  height_scale=float(params.height_scale))

        def to_screen(texture: Any) -> Any:
            return impl.sample_uv(texture, uv, mask, uv_scale=s)

        return Surface(depth=displaced, normals=normals, mask=mask, camera=gb.camera,
                       edge="clamp", to_screen=to_screen)


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity: ``direction`` (world, toward the light) and linear RGB colour."""

    direction: tuple[float, float, float] = (-0.4, 0.6, 0.7)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        o = "DirectionalLight"
        object.__setattr__(self, "direction", check_vector(o, "direction", self.direction,
                                                           unit=True))
        object.__setattr__(self, "color", check_vector(o, "color", self.color, nonneg=True))

    @classmethod
    def from_view(cls, camera: LookAtCamera, direction: tuple[float, float, float],
                  color: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> DirectionalLight:
        """The light whose view-space direction (x right, y down, z forward) for ``camera``
        is ``direction``."""
        d = check_vector("DirectionalLight", "direction", direction, unit=True)
        return cls(tuple(camera.rotation.T @ np.asarray(d)), color)


@dataclass(frozen=True, eq=False)
class Scene:
    """A mesh, a camera and a light; ``spin`` turns the model about the world up axis
    through its centre (radians), as on a turntable (camera and light stay)."""

    mesh: Mesh
    camera: LookAtCamera
    light: DirectionalLight = field(default_factory=DirectionalLight)
    uv_scale: float = 1.0
    """Texture repeats per unit of UV, > 0."""
    spin: float = 0.0
    far: float | None = None
    """Background depth, world units, behind the model's bounding sphere (None: twice the
    eye's distance to its far side)."""

    def __post_init__(self) -> None:
        for name, kind in (("mesh", Mesh), ("camera", LookAtCamera), ("light", DirectionalLight)):
            _check_type("Scene", name, getattr(self, name), kind)
        object.__setattr__(self, "uv_scale", check_real("Scene", "uv_scale", self.uv_scale,
                                                        lo=0.0, lo_open=True))
        object.__setattr__(self, "spin", check_real("Scene", "spin", self.spin))
        if self.far is not None:
            object.__setattr__(self, "far", check_real("Scene", "far", self.far, lo=0.0,
                                                       lo_open=True))

    @classmethod
    def of(cls, mesh: Mesh, *, width: int = 960, height: int = 540, fov_y: float = 35.0,
           fill: float = 0.85, uv_scale: float = 1.0,
           direction: tuple[float, float, float] | None = None,
           light_view: tuple[float, float, float] | None = None) -> Scene:
        """``mesh`` framed by a camera looking from ``direction`` (default: from the front
        and a little above; the torus from higher up, to show its hole); the light's
        view-space direction defaults to :class:`~furao.PhongComposite`'s."""
        _check_type("Scene.of", "mesh", mesh, Mesh)
        if direction is None:
            direction = VIEW_DIRECTIONS.get(mesh.name, VIEW_DIRECTIONS["default"])
        direction = check_vector("Scene.of", "direction", direction, unit=True)
        camera = LookAtCamera.framing(mesh.center, mesh.radius, width=width, height=height,
                                      fov_y=fov_y, fill=fill, direction=direction)
        light = DirectionalLight.from_view(
            camera, PhongComposite().light_dir if light_view is None else
            check_vector("Scene.of", "light_view", light_view, unit=True))
        return cls(mesh, camera, light, uv_scale)

    @classmethod
    def builtin(cls, name: str, *, width: int = 960, height: int = 540,
                **options: Any) -> Scene:
        """The built-in "sphere", "torus" or "plane", or a mesh file (see :func:`model`)."""
        return cls.of(model(name), width=width, height=height, **options)

    @property
    def model_rotation(self) -> np.ndarray:
        return rotation_about(UP, self.spin)

    def frame(self) -> RayFrame:
        """The casters' description of this frame (object space)."""
        return RayFrame.of(self.camera, self.mesh, model_rotation=self.model_rotation,
                           far=self.far)

    def view(self, caster: str | None = None) -> MeshView:
        """A :class:`MeshView` of this frame, cast by ``caster`` (None: by the backend)."""
        return MeshView(self.mesh, self.frame(), uv_scale=self.uv_scale, caster=caster)

    def gbuffer(self, caster: str = "warp:cpu") -> GBuffer:
        """Ray-cast this frame's G-buffer now."""
        return raycast(self.mesh, self.frame(), caster)

    def phong(self, base: PhongComposite | None = None) -> PhongComposite:
        """``base`` with this scene's light (in view space) and light colour."""
        base = PhongComposite() if base is None else base
        light = self.camera.rotation @ np.asarray(self.light.direction)
        return replace(base, light_dir=tuple(light), light_color=self.light.color)

    def texel_size(self, texture_shape: tuple[int, int]) -> float:
        """World length of one texel of a (Ht, Wt) texture on this mesh at ``uv_scale``."""
        return self.mesh.texel_size(texture_shape, self.uv_scale)

    def world_params(self, params: SSAOParams, texture_shape: tuple[int, int]) -> SSAOParams:
        """SSAO parameters in texels → world units (see the module doc)."""
        t = self.texel_size(texture_shape)
        params = params.in_pixels(texture_shape[1], texture_shape[0])  # relative → texels
        try:
            return replace(params, radius=float(params.radius) * t,
                           height_scale=float(params.height_scale) * t,
                           bias=params.bias * t, intensity=params.intensity * t)
        except ValueError as exc:  # a length the user gave in texels, out of range in world
            raise FuraoError(f"mesh {self.mesh.name!r}: one texel is {t:.3g} world units "
                             f"(the mesh is {self.mesh.radius:.3g} units in radius), which "
                             f"puts the SSAO lengths in texels out of range ({exc}): scale "
                             "the mesh, or give world units (texel_units=False)") from None

    def turntable(self, frames: int) -> list[Scene]:
        """``frames`` scenes spinning the model once round, 2π·k/frames for k = 0..frames−1."""
        frames = check_int("Scene.turntable", "frames", frames, lo=1, hi=100000)
        return [replace(self, spin=self.spin + 2.0 * math.pi * k / frames)
                for k in range(frames)]

    def with_size(self, width: int, height: int) -> Scene:
        return replace(self, camera=self.camera.with_size(width, height))


@overload
def render_scene(hm: HeightMap, scene: Scene, ssao: SSAOParams | None = ...,
                 phong: PhongComposite | None = ..., outputs: Iterable[str] | str = ...,
                 backend: str | Backend | None = ..., precision: str = ...,
                 caster: str | None = ..., texel_units: bool = ...,
                 to_numpy: Literal[True] = ...) -> RenderResult[HostArray]: ...


@overload
def render_scene(hm: HeightMap, scene: Scene, ssao: SSAOParams | None = ...,
                 phong: PhongComposite | None = ..., outputs: Iterable[str] | str = ...,
                 backend: str | Backend | None = ..., precision: str = ...,
                 caster: str | None = ..., texel_units: bool = ..., *,
                 to_numpy: bool) -> RenderResult[Any]: ...


@overload
def render_scene(hm: HeightMap, scene: Scene, ssao: SSAOParams | None,
                 phong: PhongComposite | None, outputs: Iterable[str] | str,
                 backend: str | Backend | None, precision: str, caster: str | None,
                 texel_units: bool, to_numpy: bool) -> RenderResult[Any]: ...


def render_scene(hm: HeightMap, scene: Scene, ssao: SSAOParams | None = None,
                 phong: PhongComposite | None = None,
                 outputs: Iterable[str] | str = ("ao", "composite"),
                 backend: str | Backend | None = None, precision: str = "float32",
                 caster: str | None = None, texel_units: bool = True,
                 to_numpy: bool = True) -> RenderResult[Any]:
    """Render ``hm`` on ``scene`` with :func:`furao.render`; ``ssao`` in texels unless
    ``texel_units`` is False (then world units); ``phong`` gets the scene's light."""
    _check_type("render_scene", "hm", hm, HeightMap)
    _check_type("render_scene", "scene", scene, Scene)
    ssao = SSAOParams() if ssao is None else ssao
    _check_type("render_scene", "ssao", ssao, SSAOParams)
    if phong is not None:
        _check_type("render_scene", "phong", phong, PhongComposite)
    if caster is not None and not isinstance(caster, str):
        raise FuraoError(f"render_scene: caster must be a str such as 'numpy' or 'warp:cpu', "
                         f"got {type(caster).__name__}")
    if check_flag("render_scene", "texel_units", texel_units):
        ssao = scene.world_params(ssao, hm.shape)
    be = backend if isinstance(backend, Backend) else get_backend(backend, precision)
    return render(hm, ssao=ssao, phong=scene.phong(phong), outputs=outputs, backend=be,
                  view=scene.view(caster or default_caster(be.name)), to_numpy=to_numpy)


def _check_type(owner: str, name: str, value: object, kind: type) -> None:
    if not isinstance(value, kind):
        raise FuraoError(f"{owner}: {name} must be a {kind.__name__}, got "
                         f"{type(value).__name__}")


def render_turntable(hm: HeightMap, scene: Scene, frames: int,
                     ssao: SSAOParams | None = None, phong: PhongComposite | None = None,
                     outputs: Iterable[str] | str = ("composite",),
                     backend: str | Backend | None = None, precision: str = "float32",
                     caster: str | None = None,
                     progress: Callable[[int, int], None] | None = None
                     ) -> list[RenderResult[HostArray]]:
    """One :func:`render_scene` per turntable frame; texture stages run in the first only
    (the HeightMap keeps them), which each frame's plan and timings show. ``progress(k, n)``
    is called after frame k (1-based). :func:`iter_turntable` gives the frames one at a time
    (a long turntable need not hold them all)."""
    return list(_turntable("render_turntable", hm, scene, frames, ssao, phong, outputs,
                           backend, precision, caster, progress))


def iter_turntable(hm: HeightMap, scene: Scene, frames: int,
                   ssao: SSAOParams | None = None, phong: PhongComposite | None = None,
                   outputs: Iterable[str] | str = ("composite",),
                   backend: str | Backend | None = None, precision: str = "float32",
                   caster: str | None = None,
                   progress: Callable[[int, int], None] | None = None
                   ) -> Iterator[RenderResult[HostArray]]:
    """:func:`render_turntable`'s frames as they are rendered; the arguments are checked
    before the first."""
    return _turntable("iter_turntable", hm, scene, frames, ssao, phong, outputs, backend,
                      precision, caster, progress)


def _turntable(owner: str, hm: HeightMap, scene: Scene, frames: int, ssao: SSAOParams | None,
               phong: PhongComposite | None, outputs: Iterable[str] | str,
               backend: str | Backend | None, precision: str, caster: str | None,
               progress: Callable[[int, int], None] | None) -> Iterator[RenderResult[HostArray]]:
    _check_type(owner, "hm", hm, HeightMap)
    _check_type(owner, "scene", scene, Scene)
    if progress is not None and not callable(progress):
        raise FuraoError(f"{owner}: progress must be a callable (k, n), got "
                         f"{type(progress).__name__}")
    be = backend if isinstance(backend, Backend) else get_backend(backend, precision)
    spins = scene.turntable(frames)
    return _turntable_frames(hm, spins, ssao, phong, outputs, be, caster, progress)


def _turntable_frames(hm: HeightMap, spins: list[Scene], ssao: SSAOParams | None,
                      phong: PhongComposite | None, outputs: Iterable[str] | str, be: Backend,
                      caster: str | None, progress: Callable[[int, int], None] | None
                      ) -> Iterator[RenderResult[HostArray]]:
    for k, frame in enumerate(spins, 1):
        yield render_scene(hm, frame, ssao, phong, outputs, be, caster=caster)
        if progress is not None:
            progress(k, len(spins))


def frame_seconds(result: RenderResult[Any]) -> dict[str, float]:
    """A result's per-stage seconds split into texture-space and per-frame totals."""
    from ..pipeline import TEXTURE_STAGES

    tex = sum(v for k, v in result.timings.items() if k in TEXTURE_STAGES)
    return {"texture": tex, "frame": result.total_seconds - tex}


__all__ = ["DirectionalLight", "MeshView", "Scene", "frame_seconds", "render_scene",
           "render_turntable"]

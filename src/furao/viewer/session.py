"""A live rendering session: one texture (and model), one backend, settings that change.

Each :meth:`LiveSession.render` recomputes only what the change invalidates, through
:func:`furao.render`'s own caching: the texture-space results live on the HeightMap (a change
of σ or edge mode makes a new HeightMap and hands it the results that do not depend on it),
and the frame's surface and AO live in the ``screen`` dict, emptied here when their inputs
change. The plan of each frame says which stages ran:

============================  ==============================================
change                         stages that run
============================  ==============================================
light, ka, kd, ks, shininess   composite
σ                              blur, albedo, composite
AO parameters                  ssao, denoise, composite
height scale, edge, camera     surface, ssao, denoise, composite (+ blur for edge)
invert, normalize              height, surface, ssao, denoise, composite
============================  ==============================================

A texture with holes (alpha = 0) fills its L* into them under the edge mode, so there a change
of edge mode re-runs L* and the height too; and its holes lie at a depth set from the radius,
so a change of radius re-runs the surface.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, cast

import numpy as np
from PIL import Image

from ..backends.base import Backend
from ..heightmap import HeightMap
from ..io import quantize
from ..panel import panel, texture_tile
from ..params import SSAOParams
from ..pipeline import HostArray, RenderResult, StagePlan, as_display, render
from ..surface import TextureView, View
from .settings import DISPLAYS, Settings, camera_direction, pitch_of

#: Texture-space results by the HeightMap options they depend on (besides the image).
_TEXTURE_KEYS: dict[str, tuple[str, ...]] = {
    "image": (), "mask": (), "lstar": (), "ab": (),
    "height": ("invert", "normalize"),
    "lstar_blurred": ("sigma", "edge"), "albedo": ("sigma", "edge"),
}
#: What depends on the edge mode as well where the texture has holes (L* is filled into the
#: holes under the edge mode, and the height is made from that L*).
_HOLE_FILLED = ("lstar", "height")
#: The texture options of :class:`~furao.viewer.settings.Settings`, in HeightMap-key order.
_OPTIONS = ("sigma", "invert", "normalize", "edge")
#: Outputs each display needs besides the composite.
_DISPLAY_OUTPUTS: dict[str, tuple[str, ...]] = {
    "composite": (), "texture": (), "height": ("height",), "ao": ("ao",),
    "albedo": ("albedo",), "normals": ("normals",), "panel": ("height", "ao"),
}
#: JPEG quality of the frames sent to the page.
JPEG_QUALITY = 90  # with full-resolution colour (4:4:4): fur is all fine detail


@dataclass
class Frame:
    """One rendered frame (its outputs on the host) and how it was made."""

    picture: Callable[[], np.ndarray]
    """Makes the uint8 (H, W, 3) or (H, W) picture the page shows (any thread may call it)."""
    display: str
    stages: tuple[StagePlan, ...]
    timings: dict[str, float]
    """Seconds per stage that ran."""
    render_seconds: float
    """Wall time of the render call, download included."""

    def encode(self) -> tuple[bytes, dict[str, Any]]:
        """The JPEG and the frame's description for the page (times in milliseconds)."""
        start = time.perf_counter()
        picture = self.picture()
        jpeg = encode_jpeg(picture)
        return jpeg, {
            "display": self.display, "width": int(picture.shape[1]),
            "height": int(picture.shape[0]),
            "stages": [{"name": s.name, "runs": s.runs, "reason": s.reason,
                        "ms": round(self.timings.get(s.name, 0.0) * 1e3, 3)}
                       for s in self.stages],
            "render_ms": round(self.render_seconds * 1e3, 3),
            "encode_ms": round((time.perf_counter() - start) * 1e3, 3),
        }


def to_uint8(result: RenderResult[HostArray], name: str) -> np.ndarray:
    """An output as uint8 for the screen (composite, AO and height without float64 copies)."""
    if name in ("composite", "ao", "height"):
        value = np.asarray(result.outputs[name], dtype=np.float32)
        scaled = np.multiply(value, 255.0, dtype=np.float32)
        np.clip(scaled, 0.0, 255.0, out=scaled)
        scaled += 0.5
        return scaled.astype(np.uint8)
    return quantize(as_display(result, name), 8)


def encode_jpeg(picture: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """uint8 (H, W) or (H, W, 3) as JPEG bytes.

    Encoded into an in-memory file where the platform has one (Linux ``memfd_create``):
    Pillow encodes into a file descriptor without holding the GIL, so the viewer's encoder
    threads run in parallel; into a ``BytesIO`` it holds the GIL throughout, so they take
    turns. The bytes are the same either way.
    """
    image = Image.fromarray(np.ascontiguousarray(picture))
    options: dict[str, Any] = {"format": "JPEG", "quality": quality, "subsampling": 0}
    try:
        fd = os.memfd_create("furao-frame", os.MFD_CLOEXEC)
    except (AttributeError, OSError):  # not Linux, or a sandbox that refuses it
        buffer = io.BytesIO()
        image.save(buffer, **options)
        return buffer.getvalue()
    with os.fdopen(fd, "w+b") as file:
        image.save(file, **options)
        file.seek(0)
        return file.read()


class LiveSession:
    """The state of one page: a texture, an optional model, a backend, the last settings.

    ``model`` is None for the texture view, else a :class:`furao.scene.geometry.Mesh` seen at
    ``frame_size`` (width, height). Not thread-safe: call it from one thread at a time.
    """

    def __init__(self, heightmap: HeightMap, backend: Backend, model: Any = None,
                 frame_size: tuple[int, int] = (960, 540)) -> None:
        self.base = heightmap
        self.backend = backend
        self.model = model
        self.frame_size = frame_size
        self.screen: dict[str, Any] = {}
        self._heightmaps: dict[tuple[Any, ...], HeightMap] = {}
        self._texture_view = cast(View, TextureView())  # frozen: its label is read-only
        self._view: tuple[tuple[float, float, float], View] | None = None
        """The model's view and the (yaw, pitch, zoom) it was made for."""
        self._last: Settings | None = None

    def defaults(self, ssao: SSAOParams | None = None, **options: Any) -> Settings:
        """Settings from the base texture's options (and, on a model, its default camera)."""
        hm = self.base
        h, w = hm.shape  # relative lengths → this texture's pixels, which the page shows
        settings = Settings(ssao=(ssao or SSAOParams()).in_pixels(w, h), sigma=hm.blur_sigma,
                            invert=hm.invert, normalize=hm.normalize, edge=hm.edge,
                            texture=(w, h), **options)
        if self.model is not None and "pitch" not in options:
            from ..scene.view import VIEW_DIRECTIONS

            direction = VIEW_DIRECTIONS.get(self.model.name, VIEW_DIRECTIONS["default"])
            settings = replace(settings, pitch=round(pitch_of(direction), 3))
        return settings

    # -- what a change invalidates ------------------------------------------------------

    def heightmap(self, s: Settings) -> HeightMap:
        """The HeightMap of ``s``'s texture options, with every kept result still valid."""
        key = tuple(getattr(s, name) for name in _OPTIONS)
        hm = self._heightmaps.get(key)
        if hm is not None:
            return hm
        base = self.base
        if key == (base.blur_sigma, base.invert, base.normalize, base.edge):
            hm = base
        else:
            hm = base.with_options(blur_sigma=s.sigma, invert=s.invert, normalize=s.normalize,
                                   edge=s.edge)
        options = dict(zip(_OPTIONS, key, strict=True))
        target = hm.cache_for(self.backend.name, self.backend.precision)
        for other_key, other in self._heightmaps.items():
            other_options = dict(zip(_OPTIONS, other_key, strict=True))
            kept = other.cache_for(self.backend.name, self.backend.precision)
            for name, depends in _TEXTURE_KEYS.items():
                if hm.mask is not None and name in _HOLE_FILLED:
                    depends = (*depends, "edge")
                if name in kept and name not in target and \
                        all(options[d] == other_options[d] for d in depends):
                    target[name] = kept[name]
        self._heightmaps = {key: hm}  # only the current one is handed on
        return hm

    def view(self, s: Settings, hm: HeightMap) -> tuple[View, SSAOParams]:
        """The frame's view and its SSAO parameters (world units on a model)."""
        if self.model is None:
            return self._texture_view, s.ssao
        from ..scene.view import Scene

        width, height = self.frame_size
        scene = Scene.of(self.model, width=width, height=height, fill=0.85 * s.zoom,
                         direction=camera_direction(s.yaw, s.pitch))
        pose = (s.yaw, s.pitch, s.zoom)
        if self._view is None or self._view[0] != pose:
            from ..scene.gbuffer import default_caster

            self._view = (pose, scene.view(default_caster(self.backend.name)))
        return self._view[1], scene.world_params(s.ssao, hm.shape)

    def _invalidate(self, s: Settings, hm: HeightMap) -> None:
        last = self._last
        if last is None:
            return
        surface_inputs = ("invert", "normalize", "edge", "yaw", "pitch", "zoom")
        # the texture view's holes sit behind every sample, a depth set from the radius
        holes_move = hm.mask is not None and self.model is None and \
            s.ssao.radius != last.ssao.radius
        if any(getattr(s, k) != getattr(last, k) for k in surface_inputs) or \
                s.ssao.height_scale != last.ssao.height_scale or holes_move:
            self.screen.clear()
        elif s.ssao != last.ssao:
            self.screen.pop("ao", None)

    # -- frames -------------------------------------------------------------------------

    def result(self, s: Settings,
               outputs: tuple[str, ...]) -> tuple[RenderResult[HostArray], HeightMap]:
        """Render ``outputs`` for ``s``, recomputing only what changed since the last call."""
        hm = self.heightmap(s)
        view, ssao = self.view(s, hm)
        kept = dict(self.screen)  # the last good frame's surface and AO (render stores new ones)
        self._invalidate(s, hm)
        if "surface" not in self.screen:  # a new surface: no old one held beside it (memory)
            kept = {}
        try:
            result = render(hm, ssao=ssao, phong=s.phong, outputs=outputs,
                            backend=self.backend, view=view, screen=self.screen)
        except BaseException:
            # back to the last good frame's AO (or to nothing kept, after a new surface): the
            # screen may hold a surface of ``s`` by now
            self.screen.clear()
            self.screen.update(kept)
            raise
        self._last = s
        return result, hm

    def render(self, s: Settings) -> Frame:
        """The frame the page shows for ``s``."""
        start = time.perf_counter()
        outputs = ("composite", *_DISPLAY_OUTPUTS[s.display])
        result, hm = self.result(s, outputs)
        return Frame(picture=partial(self.picture, s, result, hm), display=s.display,
                     stages=result.plan.stages, timings=dict(result.timings),
                     render_seconds=time.perf_counter() - start)

    def picture(self, s: Settings, result: RenderResult[HostArray], hm: HeightMap) -> np.ndarray:
        """``s.display`` of ``result`` as uint8 (reads only ``result`` and ``hm``)."""
        assert s.display in DISPLAYS
        if s.display == "texture":
            return quantize(texture_tile(hm.image, linear=hm.linear), 8)
        if s.display == "panel":
            tiles = [("texture", texture_tile(hm.image, linear=hm.linear))]
            if self.model is None:
                tiles.append(("height (L*)", as_display(result, "height")))
            tiles += [(f"AO ({s.ssao.label})", as_display(result, "ao")),
                      ("composite", as_display(result, "composite"))]
            return panel(tiles)
        return to_uint8(result, s.display)

"""The plan (which stages a request needs, and why) and :func:`render`.

Requested outputs decide the stages: a height map alone never runs SSAO or the composite;
L* alone never computes a*, b*; σ = 0, blur < 2, ka = 0 and ks = 0 turn their work off.
Texture-space results are kept on the HeightMap per backend, so later frames of the same
texture skip them (the plan says so).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, replace
from functools import cache, partial
from typing import Any, Generic, Literal, NoReturn, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from . import backends, deshade, direction, holes, replay, resources
from .backends.base import Backend
from .heightmap import HeightMap
from .params import PRECISIONS, PhongComposite, SSAOParams, check_choice, check_flag
from .sampling import gaussian_weights, samples_for
from .surface import Surface, TextureView, View
from .validation import FuraoError

#: Largest relief s·h (plus the SSAO radius) in view units: beyond it float32 depth
#: differences, squared in the normals and in SSAO, would overflow (FLT_MAX ≈ 3.4e38 > 1e30).
MAX_RELIEF = 1e15

#: Every output :func:`render` can return.
OUTPUTS: tuple[str, ...] = (
    "lstar", "height", "lstar_blurred", "albedo", "depth", "normals", "ao", "composite",
    "direction",
)
#: Stages in execution order; the first four are texture space (kept across frames).
STAGES: tuple[str, ...] = (
    "upload", "lab", "deshade", "height", "blur", "albedo", "direction", "surface", "ssao",
    "denoise", "composite", "download",
)
TEXTURE_STAGES = ("upload", "lab", "deshade", "height", "blur", "albedo", "direction")


@dataclass(frozen=True)
class StagePlan:
    """One stage of a plan: whether it runs, and why (or why not)."""

    name: str
    runs: bool
    reason: str


@dataclass(frozen=True)
class Plan:
    """The stages one :func:`render` call runs, in order, each with its reason."""

    backend: str
    view: str
    outputs: tuple[str, ...]
    stages: tuple[StagePlan, ...]
    needs: frozenset[str] = frozenset()
    """Every intermediate the outputs depend on ("lstar", "ab", "height", …)."""

    def runs(self, name: str) -> bool:
        """Whether stage ``name`` runs."""
        return any(s.name == name and s.runs for s in self.stages)

    def noting(self, name: str, note: str) -> Plan:
        """This plan with ``note`` added to the reason of stage ``name``."""
        stages = tuple(replace(s, reason=f"{s.reason}; {note}") if s.name == name else s
                       for s in self.stages)
        return replace(self, stages=stages)

    def with_reason(self, name: str, reason: str) -> Plan:
        """This plan with the reason of stage ``name`` replaced by ``reason``."""
        stages = tuple(replace(s, reason=reason) if s.name == name else s for s in self.stages)
        return replace(self, stages=stages)

    def explain(self) -> str:
        """A readable table: each stage run or skipped, and why."""
        lines = [f"plan on {self.backend} ({self.view}), outputs: {', '.join(self.outputs)}"]
        width = max(len(s.name) for s in self.stages)
        for s in self.stages:
            mark = "run " if s.runs else "skip"
            lines.append(f"  {mark} {s.name:<{width}}  {s.reason}")
        return "\n".join(lines)


class MissingOutput(FuraoError, AttributeError):
    """An output that the render was not asked for (an AttributeError too, so ``hasattr``
    and ``getattr(result, name, None)`` treat it as absent)."""


#: A host output of :func:`render`: float32 or float64 as the backend computes.
HostArray = NDArray[np.floating[Any]]
ArrayT = TypeVar("ArrayT")


class _Output:
    """One output of a :class:`RenderResult` as a read-only attribute of that name; its
    docstring gives the shape and range."""

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, result: None, owner: type) -> _Output: ...

    @overload
    def __get__(self, result: RenderResult[ArrayT], owner: type) -> ArrayT: ...

    def __get__(self, result: RenderResult[Any] | None, owner: type) -> Any:
        return self if result is None else result._output(self.name)

    def __set__(self, result: RenderResult[Any], value: NoReturn) -> None:
        raise AttributeError(f"{self.name} is read-only: the outputs are in .outputs")


@dataclass
class RenderResult(Generic[ArrayT]):
    """The outputs of :func:`render`, per-stage seconds and the plan. ``ArrayT`` is
    :data:`HostArray` (NumPy, the default) or the backend's device array
    (``to_numpy=False``). Texture-space outputs are (H, W[, C]) of the texture; screen-space
    ones (depth, normals, ao, composite) are of the frame, the texture's size in the
    texture view."""

    outputs: dict[str, ArrayT]
    timings: dict[str, float]
    """Seconds per stage that ran: device time between queue markers on a GPU backend (Warp
    CUDA, OpenCL on a GPU; the call waits once, at its end), host wall time with the device
    synchronised around the stage elsewhere."""
    plan: Plan
    backend: str

    def _output(self, name: str) -> ArrayT:
        try:
            return self.outputs[name]
        except KeyError:
            raise MissingOutput(f"{name!r} is not among this render's outputs "
                                f"({', '.join(self.outputs)}): ask for it in outputs=") from None

    lstar = _Output("(H, W) CIE L* of the texture, 0–100 for sRGB input.")
    height = _Output("(H, W) height h = L*/100 (after invert / normalize), in [0, 1] for sRGB "
                     "input.")
    lstar_blurred = _Output("(H, W) L* after the de-shading blur (σ = ``blur_sigma`` px).")
    albedo = _Output("(H, W, 3) de-shaded diffuse albedo, linear RGB ≥ 0.")
    direction = _Output("(H, W, 2) fur direction: angle θ in [0, π) rad, confidence in [0, 1].")
    depth = _Output("(h, w) view-space depth z > 0 of the frame (texture view: 1 + s − s·h, px).")
    normals = _Output("(h, w, 3) unit view-space normals, toward the camera (n_z < 0).")
    ao = _Output("(h, w) ambient accessibility A in [0, 1]: 1 is unoccluded (and masked "
                 "pixels).")
    composite = _Output("(h, w, 3) the Phong composite, sRGB-encoded in [0, 1].")

    @property
    def total_seconds(self) -> float:
        return float(sum(self.timings.values()))


def _check_outputs(outputs: Iterable[str] | str) -> tuple[str, ...]:
    if isinstance(outputs, str):
        wanted: tuple[object, ...] = (outputs,)
    else:
        try:
            if isinstance(outputs, (bytes, bytearray)):
                raise TypeError
            wanted = tuple(outputs)
        except TypeError:
            raise FuraoError(f"outputs must be a name or a sequence of names from "
                             f"{', '.join(OUTPUTS)}, got {type(outputs).__name__}") from None
    if not wanted:
        raise FuraoError("outputs is empty: ask for at least one of " + ", ".join(OUTPUTS))
    unknown = [o for o in wanted if o not in OUTPUTS]
    if unknown:
        raise FuraoError(f"unknown output(s) {', '.join(map(repr, unknown))}: use "
                         + ", ".join(OUTPUTS))
    return tuple(dict.fromkeys(wanted))  # type: ignore[arg-type]


def make_plan(hm: HeightMap, outputs: Iterable[str] | str, ssao: SSAOParams,
              phong: PhongComposite, backend: str, view: View | None = None,
              kept: Iterable[str] = ()) -> Plan:
    """Decide the stages for ``outputs``; ``kept`` names texture results already computed."""
    wanted = _check_outputs(outputs)
    view = TextureView() if view is None else view
    kept = set(kept)
    need = set(wanted)
    if "composite" in need:
        need |= {"albedo", "normals"}
        if phong.needs_ao:
            need.add("ao")
        if phong.strands:
            need.add("direction")
    if "ao" in need:
        need.add("normals")
    if need & {"depth", "normals"}:
        need.add("height")
    retinex = hm.deshade == "retinex"
    if "albedo" in need:
        need |= {"ab"} | ({"lstar_deshaded"} if retinex else {"lstar_blurred"})
    deshaded_height = retinex and hm.deshade_height
    if deshaded_height and "height" in need:
        need.add("lstar_deshaded")
    if need & {"height", "lstar_blurred", "lstar_deshaded", "direction"}:
        need.add("lstar")

    stages: list[StagePlan] = []

    def add(name: str, runs: bool, reason: str) -> None:
        stages.append(StagePlan(name, runs, reason))

    def texture(name: str, key: str, needed: bool, reason: str) -> None:
        if not needed:
            add(name, False, f"not needed for {', '.join(wanted)}")
        elif key in kept:
            add(name, False, "kept from an earlier frame of this texture")
        else:
            add(name, True, reason)

    lab_keys = {"lstar", "ab"} if "ab" in need else {"lstar"}
    lab_needed = bool(need & lab_keys)
    lab_kept = lab_keys <= kept
    add("upload", lab_needed and not lab_kept,
        "image to the device" if lab_needed and not lab_kept else
        ("texture results kept from an earlier frame" if lab_needed else "nothing to upload"))
    if not lab_needed:
        add("lab", False, f"not needed for {', '.join(wanted)}")
    elif lab_kept:
        add("lab", False, "kept from an earlier frame of this texture")
    else:
        add("lab", True, "decode + L*, a*, b* (albedo needs a*, b*)" if "ab" in need
            else "decode + L* only (no output needs a*, b*: only Y is computed)")
    texture("deshade", "lstar_deshaded", "lstar_deshaded" in need,
            f"multi-scale Retinex: illumination from log Y at σ = {hm.illumination_sigma:g} px"
            " (×¼, ×1, ×4)"
            " divided out of " + " and ".join(
                k for k, on in (("albedo", "albedo" in need),
                                ("height", deshaded_height and "height" in need)) if on))
    texture("height", "height", "height" in need,
            ("h = de-shaded L*/100" if deshaded_height else "h = L*/100")
            + (", inverted" if hm.invert else "")
            + (", min-max normalised" if hm.normalize else ""))
    if "lstar_blurred" in need and hm.blur_sigma == 0.0:
        add("blur", False, "σ = 0 is the identity: blurred L* is L*")
    else:
        taps = gaussian_weights(hm.blur_sigma).size
        texture("blur", "lstar_blurred", "lstar_blurred" in need,
                f"separable Gaussian σ = {hm.blur_sigma:g} px ({taps} taps, {hm.edge})")
    texture("albedo", "albedo", "albedo" in need,
            "photo RGB / illumination (Retinex)" if retinex else
            "Lab(blurred L*, a*, b*) → linear RGB")
    opts = hm.direction_options
    texture("direction", "direction", "direction" in need,
            f"structure tensor of L* (derivative σ {opts.derivative_sigma:g} px, "
            f"integration σ {opts.sigma:g} px)"
            + (", edited on the host" if opts.edits else ""))
    surface_needed = bool(need & {"depth", "normals"})
    if surface_needed and "surface" in kept:
        add("surface", False, "kept in the caller's screen dict from a previous frame")
    else:
        add("surface", surface_needed,
            f"{view.label}: depth and normals, height scale {ssao.height_scale:g}"
            if surface_needed else f"not needed for {', '.join(wanted)}")
    if "ao" in need and "ao" in kept:
        add("ssao", False, "kept in the caller's screen dict from a previous frame")
        add("denoise", False, "kept with the AO")
    elif "ao" in need:
        add("ssao", True, f"{ssao.label}, R = {ssao.radius:g}"
            + (", masked pixels skipped" if hm.mask is not None else ""))
        add("denoise", ssao.denoises,
            f"{ssao.blur}×{ssao.blur} box" if ssao.denoises else
            f"blur = {ssao.blur}: the identity")
    elif "composite" in need:
        add("ssao", False, "ka = 0: the composite has no ambient term")
        add("denoise", False, "no SSAO")
    else:
        add("ssao", False, f"not needed for {', '.join(wanted)}")
        add("denoise", False, "no SSAO")
    if "composite" in need:
        terms = ["ambient (AO)" if phong.needs_ao else None,
                 "diffuse" if phong.kd > 0 else None,
                 ("Kajiya–Kay strand specular" if phong.strands else "specular")
                 if phong.ks > 0 else None]
        add("composite", True, "Phong: " + (" + ".join(t for t in terms if t) or "black")
            + ("" if phong.ks > 0 else " (ks = 0: no specular code)"))
    else:
        add("composite", False, f"not needed for {', '.join(wanted)}")
    add("download", True, "results to NumPy")
    return Plan(backend=backend, view=view.label, outputs=wanted, stages=tuple(stages),
                needs=frozenset(need))


class _Clock:
    """Per-stage seconds. On a backend with stage markers (a GPU: see
    :class:`furao.backends.base.StageMarks`) each stage is bracketed by two markers on the
    device's queue and the call waits once, in :meth:`finish`: the stage times are device
    times, and the host enqueues the next stage while the device runs this one. Elsewhere
    the device is synchronised around each stage and the stage times are host wall time."""

    def __init__(self, backend: Backend) -> None:
        self.backend = backend
        self.seconds: dict[str, float] = {}
        marks = getattr(backend.impl, "stage_marks", None)
        self.marks = marks() if marks is not None else None
        self._marked: list[tuple[str, Any, Any]] = []

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        marks = self.marks
        try:
            if marks is None:
                self.backend.impl.synchronize()
                start = time.perf_counter()
            else:
                first = marks.mark()
            yield
            if marks is None:
                self.backend.impl.synchronize()
            else:
                self._marked.append((name, first, marks.mark()))
        except FuraoError:
            raise
        except Exception as exc:
            if resources.is_out_of_memory(exc):
                raise FuraoError(f"out of memory on {self.backend.name} in the {name} stage: "
                                 "lower the image size or ask for fewer outputs") from None
            raise
        if marks is None:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start

    def finish(self) -> dict[str, float]:
        """Wait for the device (once) and return the seconds of every stage."""
        if self.marks is not None:
            self.backend.impl.synchronize()
            for name, first, last in self._marked:
                self.seconds[name] = self.seconds.get(name, 0.0) + self.marks.seconds(first, last)
            self._marked.clear()
        return self.seconds


def _backend_for(backend: object, precision: object) -> Backend:
    if precision is not None:
        check_choice("render", "precision", precision, PRECISIONS)
    if isinstance(backend, Backend):
        if precision is not None and precision != backend.precision:
            raise FuraoError(f"precision = {precision!r}, but backend {backend.name} computes "
                             f"in {backend.precision}: give one or the other")
        return backend
    if backend is not None and not isinstance(backend, str):
        raise FuraoError(f"backend must be a name (see furao.backends.available()), a "
                         f"furao.backends.Backend or None, got {type(backend).__name__}")
    return backends.get(backend, "float32" if precision is None else str(precision))


def _check_view(view: object) -> View:
    if view is None:
        return TextureView()
    if not callable(getattr(view, "surface", None)) or not isinstance(
            getattr(view, "label", None), str):
        raise FuraoError(f"view must be a furao view (TextureView or a furao.scene view), "
                         f"got {type(view).__name__}")
    return view  # type: ignore[return-value]


def _largest_height(hm: HeightMap) -> float:
    """An upper bound on |h| from the image alone: 1 for encoded input, L*(max)/100 if linear."""
    if not hm.linear or hm.image.dtype.kind != "f" or hm.normalize:
        return 1.0
    top = max(float(np.max(hm.image[..., : min(3, hm.image.shape[2])])), 0.0)
    return max(1.0, (116.0 * top ** (1.0 / 3.0) - 16.0) / 100.0)


def _check_range(hm: HeightMap, plan: Plan, ssao: SSAOParams) -> None:
    """Refuse plans whose float32 depth, normals or SSAO would overflow (before computing)."""
    if "height" not in plan.needs or not plan.needs & {"depth", "normals", "ao"}:
        return
    top = _largest_height(hm)
    reach = float(ssao.height_scale) * top + (float(ssao.radius) if "ao" in plan.needs else 0.0)
    if reach > MAX_RELIEF:
        raise FuraoError(f"height_scale × the largest height ({ssao.height_scale:g} × {top:g})"
                         + (f" + radius {ssao.radius:g}" if "ao" in plan.needs else "")
                         + f" = {reach:.16g} is above {MAX_RELIEF:g}, where float32 depth and "
                         "normals overflow: lower height_scale or radius")


def _check_memory(hm: HeightMap, plan: Plan, be: Backend, kept: Iterable[str],
                  max_pixels: int | None, view: View) -> None:
    h, w = hm.shape
    resources.check_pixels("the image", h, w, max_pixels)
    if (frame := getattr(view, "shape", None)) is not None:  # a model's frame
        resources.check_pixels("the frame", int(frame[0]), int(frame[1]), max_pixels)
    need = resources.estimate(plan.needs - set(kept), h, w, hm.image.shape[2],
                              hm.image.dtype.itemsize, be.dtype.itemsize, be.impl)
    resources.check_memory(need, be.impl, f"rendering {w}×{h} px on {be.name}")


def _frame_stages(be: Backend, plan: Plan, view: View, mask: np.ndarray | None,
                  ssao: SSAOParams, phong: PhongComposite, edge: str, held: dict[str, Any],
                  inputs: dict[str, Any],
                  stage: Callable[[str], AbstractContextManager[None]],
                  ) -> tuple[Surface | None, dict[str, Any], Plan]:
    """The per-frame stages of ``plan`` (surface, SSAO, denoise, composite) from the texture
    results ``inputs`` ("height", "albedo", "direction", "mask": device arrays or None) and
    the surface and AO ``held`` from a previous frame; each stage runs inside ``stage(name)``.
    Returns the surface, the screen-space results ("ao", "composite"; "_new" names those
    this call made) and the plan with the SSAO kernel's choice noted."""
    impl = be.impl
    out: dict[str, Any] = {"_new": set()}
    surface: Surface | None = None
    if plan.runs("surface"):
        with stage("surface"):
            surface = view.surface(be, inputs["height"], inputs["mask"], ssao, edge)
            if mask is not None and isinstance(view, TextureView):  # holes never occlude
                surface.depth = holes.open_holes(impl, surface.depth, mask, float(ssao.radius))
        out["_new"].add("surface")
    surface = surface or held.get("surface")
    if plan.runs("ssao"):
        assert surface is not None
        with stage("ssao"):
            out["ao"] = impl.ssao(surface.depth, surface.normals, surface.mask, surface.camera,
                                  ssao, samples_for(ssao), surface.edge)
        explain = getattr(impl, "explain_ssao", None)  # the backend's kernel choice, if any
        if explain is not None:
            plan = plan.noting("ssao", f"{be.name}, " + explain(
                surface.camera, ssao, surface.edge, surface.mask is not None,
                tuple(surface.depth.shape[:2])))
        if plan.runs("denoise"):
            with stage("denoise"):
                out["ao"] = impl.denoise(out["ao"], surface.mask, ssao.blur)
        out["_new"].add("ao")
    elif "ao" in plan.needs and "ao" in held:
        out["ao"] = held["ao"]
    if plan.runs("composite"):
        assert surface is not None
        with stage("composite"):
            albedo = inputs["albedo"]
            if surface.to_screen is not None:
                albedo = surface.to_screen(albedo)
            args = (albedo, out.get("ao"), surface.normals, surface.depth, surface.mask,
                    surface.camera, phong)
            out["composite"] = (impl.strand_composite(*args, inputs["direction"])
                                if phong.strands else impl.composite(*args))
    return surface, out, plan


@cache
def _defaults() -> tuple[SSAOParams, PhongComposite]:
    """The default parameters, made once (both are frozen; validating them each frame costs
    more than a small GPU kernel)."""
    return SSAOParams(), PhongComposite()


@overload
def render(hm: HeightMap, ssao: SSAOParams | None = ..., phong: PhongComposite | None = ...,
           outputs: Iterable[str] | str = ..., backend: str | Backend | None = ...,
           precision: str | None = ..., view: View | None = ...,
           to_numpy: Literal[True] = ..., screen: dict[str, Any] | None = ...,
           max_pixels: int | None = ...) -> RenderResult[HostArray]: ...


@overload
def render(hm: HeightMap, ssao: SSAOParams | None = ..., phong: PhongComposite | None = ...,
           outputs: Iterable[str] | str = ..., backend: str | Backend | None = ...,
           precision: str | None = ..., view: View | None = ..., *,
           to_numpy: bool, screen: dict[str, Any] | None = ...,
           max_pixels: int | None = ...) -> RenderResult[Any]: ...


@overload
def render(hm: HeightMap, ssao: SSAOParams | None, phong: PhongComposite | None,
           outputs: Iterable[str] | str, backend: str | Backend | None,
           precision: str | None, view: View | None, to_numpy: bool,
           screen: dict[str, Any] | None = ...,
           max_pixels: int | None = ...) -> RenderResult[Any]: ...


def render(hm: HeightMap, ssao: SSAOParams | None = None, phong: PhongComposite | None = None,
           outputs: Iterable[str] | str = ("ao", "composite"), backend: str | Backend | None = None,
           precision: str | None = None, view: View | None = None,
           to_numpy: bool = True, screen: dict[str, Any] | None = None,
           max_pixels: int | None = None) -> RenderResult[Any]:
    """Run the stages ``outputs`` need on one backend; return outputs, timings and the plan.

    ``backend``: a name (see :func:`furao.backends.get`), a Backend, or None for
    FURAO_BACKEND / the fastest available. ``view``: the texture view (default) or a scene
    view from :mod:`furao.scene`. Outputs are NumPy arrays unless ``to_numpy=False``.
    ``screen``: a dict that keeps this frame's "surface" and "ao" for the next call (an
    interactive viewer's); the caller removes an entry when its inputs change.
    Before computing, the image is checked against ``max_pixels`` (see
    :mod:`furao.resources`), the plan's peak memory against what is available, and the
    relief against float32's range; each refusal is a one-line :class:`FuraoError`.
    """
    if not isinstance(hm, HeightMap):
        raise FuraoError(f"render needs a furao.HeightMap, got {type(hm).__name__}")
    ssao = _defaults()[0] if ssao is None else ssao
    phong = _defaults()[1] if phong is None else phong
    if not isinstance(ssao, SSAOParams):
        raise FuraoError(f"ssao must be furao.SSAOParams, got {type(ssao).__name__}")
    if not isinstance(phong, PhongComposite):
        raise FuraoError(f"phong must be furao.PhongComposite, got {type(phong).__name__}")
    to_numpy = check_flag("render", "to_numpy", to_numpy)
    view = _check_view(view)
    # relative lengths → texture pixels (a model's view takes scene units only)
    ssao = ssao.in_pixels(hm.shape[1], hm.shape[0], model_view=not isinstance(view, TextureView))
    be = _backend_for(backend, precision)
    if phong.strands and not isinstance(view, TextureView):
        raise FuraoError("specular='kajiya-kay' needs the texture view: the direction field is "
                         "in texture space and has no mapping to a model's screen yet")
    kept = hm.cache_for(be.name, be.precision)
    if screen is not None and not isinstance(screen, dict):
        raise FuraoError(f"screen must be a dict (or None), got {type(screen).__name__}")
    if screen and (set(screen) - {"surface", "ao"} or
                   ("surface" in screen and not isinstance(screen["surface"], Surface))):
        raise FuraoError("screen holds what an earlier call of render put there (its "
                         "'surface' and 'ao'): pass an empty dict first")
    held = screen is not None  # a caller (the viewer) that keeps this frame's surface and AO
    screen = {} if screen is None else screen
    if "surface" not in screen:
        screen.pop("ao", None)  # AO is of its surface
    elif isinstance(view, TextureView) and \
            tuple(screen["surface"].depth.shape[:2]) != tuple(hm.shape):
        h, w = screen["surface"].depth.shape[:2]
        raise FuraoError(f"screen holds the surface of a {w}×{h} frame, not of this "
                         f"{hm.shape[1]}×{hm.shape[0]} texture: empty screen when the texture "
                         "changes")
    plan = make_plan(hm, outputs, ssao, phong, be.name, view, set(kept) | set(screen))
    _check_range(hm, plan, ssao)
    _check_memory(hm, plan, be, set(kept) | set(screen), max_pixels, view)
    clock = _Clock(be)
    impl = be.impl
    mask = hm.mask

    if plan.runs("upload"):
        with clock.stage("upload"):
            kept["image"] = be.prepare_image(hm.image, linear=hm.linear)
            kept["mask"] = None if mask is None else impl.to_device(mask)
    if plan.runs("lab"):
        with clock.stage("lab"):
            lstar, ab = impl.lab(kept["image"], linear=hm.linear,
                                 lstar_only="ab" not in plan.needs)
            if mask is not None:  # holes: the fur's continuation, not the hidden RGB
                lstar = holes.fill_holes(impl, lstar, mask, hm.edge)
            kept["lstar"] = lstar
            if ab is not None:
                kept["ab"] = ab
    if plan.runs("deshade"):
        with clock.stage("deshade"):
            kept["illumination"], kept["lstar_deshaded"] = deshade.retinex_on(
                be, kept["lstar"], hm.illumination_sigma, hm.edge)
    if plan.runs("height"):
        with clock.stage("height"):
            source = (kept["lstar_deshaded"] if hm.deshade == "retinex" and hm.deshade_height
                      else kept["lstar"])
            kept["height"] = impl.height(source, invert=hm.invert, normalize=hm.normalize)
    if plan.runs("blur"):
        with clock.stage("blur"):
            weights = gaussian_weights(hm.blur_sigma)
            kept["lstar_blurred"] = (
                impl.blur(kept["lstar"], weights, hm.edge) if mask is None
                else holes.masked_blur(impl, kept["lstar"], mask, weights, hm.edge))
    if hm.blur_sigma == 0.0 and "lstar" in kept:
        kept.setdefault("lstar_blurred", kept["lstar"])
    if plan.runs("albedo"):
        with clock.stage("albedo"):
            kept["albedo"] = (
                deshade.retinex_albedo_on(be, kept["lstar"], kept["ab"], kept["illumination"])
                if hm.deshade == "retinex" else impl.albedo(kept["lstar_blurred"], kept["ab"]))
    if plan.runs("direction"):
        with clock.stage("direction"):
            kept["direction"] = direction.field_on(be, kept["lstar"], hm.direction_options,
                                                   hm.edge)
    used = {"height": plan.runs("surface"), "mask": plan.runs("surface"),
            "albedo": plan.runs("composite"), "direction": plan.runs("composite")}
    inputs = {name: kept.get(name) if on else None for name, on in used.items()}
    frame_stages = partial(_frame_stages, be, plan, view, mask, ssao, phong, hm.edge,
                           dict(screen))
    replays = replay.replays_for(be) if not held else None
    replayed = None
    key = (replay.structure(be, hm.shape, ssao, phong, hm.edge, plan, view, mask)
           if replays is not None else None)
    if replays is not None and key is not None:
        replayed = replays.frame(key, plan, inputs, frame_stages, clock)
    if replayed is not None:
        surface, screen_out, plan = replayed
    else:
        surface, screen_out, plan = frame_stages(inputs, clock.stage)
    screen.update({k: v for k, v in (("surface", surface), ("ao", screen_out.get("ao")))
                   if v is not None and k in screen_out.get("_new", ())})

    results: dict[str, Any] = {}
    with clock.stage("download"):
        for name in plan.outputs:
            if name in ("depth", "normals"):
                assert surface is not None
                value = surface.depth if name == "depth" else surface.normals
            elif name in screen_out:
                value = screen_out[name]
            else:
                value = kept[name]
            if replays is not None and replayed is not None and not to_numpy \
                    and name not in kept:
                value = replays.detach(value)  # the graph's buffers are rewritten next frame
            results[name] = impl.to_numpy(value) if to_numpy else value
    timings = clock.finish()
    if not to_numpy:
        timings.pop("download", None)
    return RenderResult(outputs=results, timings=timings, plan=plan, backend=be.name)


def as_display(result: RenderResult[Any], name: str) -> np.ndarray:
    """An output as a float [0, 1] picture: L* / 100, height, AO and composite as they are,
    albedo sRGB-encoded, normals mapped from [−1, 1]."""
    from .colour import srgb_encode

    value = np.asarray(result.outputs[name], dtype=np.float64)
    if name in ("lstar", "lstar_blurred"):
        return np.clip(value / 100.0, 0.0, 1.0)
    if name == "albedo":
        return np.clip(srgb_encode(value), 0.0, 1.0)
    if name == "normals":
        return np.clip(value * 0.5 + 0.5, 0.0, 1.0)
    if name == "depth":
        lo, hi = float(value.min()), float(value.max())
        return (value - lo) / (hi - lo) if hi > lo else np.zeros_like(value)
    return np.clip(value, 0.0, 1.0)

"""The one Protocol every compute backend implements, and the checked stage API on top of it.

A backend module provides a class satisfying :class:`ComputeBackend`: data movement plus one
method per SPEC stage, taking and returning the backend's own device arrays, already checked.
:class:`Backend` wraps any such object with the user-facing stage API: it validates host
inputs, makes the host-side numbers (Gaussian taps, SSAO sample sets), uploads, calls the
stage, and downloads unless ``to_numpy=False``. So a backend holds only kernels and transfers.

Array conventions (all C-contiguous, floats in the backend's ``dtype``):
images (H, W, C) uint8 / uint16 / float, C in 1..4 (alpha, if any, last and ignored here);
planes (H, W); vectors (H, W, 3); uv (H, W, 2); masks (H, W) uint8 with 1 = no surface, or
None when no pixel is masked.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..params import EDGES as _EDGES
from ..params import (
    MAX_HEIGHT_SCALE,
    Camera,
    Edge,
    PhongComposite,
    SSAOParams,
    check_choice,
    check_flag,
    check_real,
    check_sigma,
)
from ..sampling import SampleSet, gaussian_weights, samples_for
from ..validation import (
    FuraoError,
    as_field,
    as_image,
    as_mask,
    as_normals,
    as_plane,
)

DeviceArray = Any


class DeviceClock(Protocol):
    """A device clock: markers enqueued on the backend's queue around timed work.

    A backend may offer one through the optional ``device_clock() -> DeviceClock | None``
    method (None: time on the host after ``synchronize()``); :mod:`furao.bench` times
    through it and nothing else.
    """

    clock: str
    """Name of the clock, recorded with every result (e.g. "cuda-events")."""

    def start(self) -> None:
        """Enqueue the start marker (does not wait)."""
        ...

    def stop(self) -> float:
        """Enqueue the stop marker, wait for it, return seconds since the start marker."""
        ...


class StageMarks(Protocol):
    """Queue markers that time a pipeline's stages on the device without waiting between them.

    A backend whose device runs apart from the host (a GPU) may offer them through the
    optional ``stage_marks() -> StageMarks | None`` method; :func:`furao.render` then
    enqueues a marker before and after each stage and waits once, at the end of the call,
    instead of synchronising around every stage.
    """

    clock: str
    """Name of the clock (e.g. "cuda-events")."""

    def mark(self) -> Any:
        """Enqueue a marker after the work enqueued so far (does not wait)."""
        ...

    def seconds(self, start: Any, stop: Any) -> float:
        """Device seconds between two markers, once the queue has reached ``stop``."""
        ...


@runtime_checkable
class ComputeBackend(Protocol):
    """What a backend module implements. Inputs are checked; arrays are the backend's own."""

    name: str
    """Registry name, e.g. "numpy", "warp:cuda:0", "opencl:pocl"."""
    precision: str
    """"float32" or "float64"."""
    dtype: np.dtype
    """The working float dtype, matching ``precision``."""
    device: str
    """Human-readable device description."""

    def to_device(self, host: np.ndarray) -> DeviceArray:
        """Copy a C-contiguous NumPy array to the device (dtype kept)."""
        ...

    def to_numpy(self, array: DeviceArray) -> np.ndarray:
        """Copy a device array back to a NumPy array (the caller's own: never a view of the
        device array, also where the device is the host)."""
        ...

    def from_native(self, obj: object) -> DeviceArray | None:
        """Adopt ``obj`` without a copy if it is this backend's array (or interop), else None."""
        ...

    def synchronize(self) -> None:
        """Wait until all queued device work has finished."""
        ...

    def lab(self, image: DeviceArray, *, linear: bool,
            lstar_only: bool) -> tuple[DeviceArray, DeviceArray | None]:
        """Decode (stage 1) and convert to L*a*b* (stage 2).

        Returns (L* (H, W), a*b* (H, W, 2)); with ``lstar_only`` only Y is computed and the
        second item is None.
        """
        ...

    def height(self, lstar: DeviceArray, *, invert: bool, normalize: bool) -> DeviceArray:
        """h = L*/100, then optionally 1 − h, then optionally min–max to [0, 1] (stage 3)."""
        ...

    def blur(self, plane: DeviceArray, weights: np.ndarray, edge: str) -> DeviceArray:
        """Separable blur with the odd-length float64 ``weights``: rows, then columns."""
        ...

    def albedo(self, lstar_blurred: DeviceArray, ab: DeviceArray) -> DeviceArray:
        """Lab(L*_blurred (H, W), a*b* (H, W, 2)) → linear RGB (H, W, 3), negatives → 0."""
        ...

    def texture_surface(
        self, height: DeviceArray, *, height_scale: float, z0: float, edge: str
    ) -> tuple[DeviceArray, DeviceArray]:
        """Texture view (stage 4): depth z0 − s·h and the height-map normals."""
        ...

    def sample_uv(
        self, texture: DeviceArray, uv: DeviceArray, mask: DeviceArray | None, *, uv_scale: float
    ) -> DeviceArray:
        """Bilinear, wrap-addressed lookup of a (Ht, Wt, C) texture at uv·uv_scale → (H, W, C).

        Texel coordinates: x = u·Wt, y = (1 − v)·Ht (v points up, rows go down); masked pixels
        get 0.
        """
        ...

    def displace(
        self,
        depth: DeviceArray,
        normals: DeviceArray,
        height: DeviceArray,
        mask: DeviceArray | None,
        *,
        height_scale: float,
    ) -> DeviceArray:
        """Mesh view (stage 4): depth − s·h·|n_z| on unmasked pixels."""
        ...

    def ssao(
        self,
        depth: DeviceArray,
        normals: DeviceArray,
        mask: DeviceArray | None,
        camera: Camera,
        params: SSAOParams,
        samples: SampleSet,
        edge: str,
    ) -> DeviceArray:
        """Raw ambient occlusion A in [0, 1] (stage 5, no denoise); masked pixels get 1."""
        ...

    # Optional, not part of the checked Protocol: ``device_clock() -> DeviceClock | None``
    # (see DeviceClock), ``stage_marks() -> StageMarks | None`` (see StageMarks) and
    # ``explain_ssao(camera, params, edge, masked, shape) -> str`` (which SSAO kernel runs
    # and why, for plan.explain()).

    def denoise(self, ao: DeviceArray, mask: DeviceArray | None, size: int) -> DeviceArray:
        """size×size box average of A (size >= 2), masked pixels excluded, clamp edges."""
        ...

    def composite(
        self,
        albedo: DeviceArray,
        ao: DeviceArray | None,
        normals: DeviceArray,
        depth: DeviceArray,
        mask: DeviceArray | None,
        camera: Camera,
        phong: PhongComposite,
    ) -> DeviceArray:
        """Phong (stage 6) → sRGB-encoded (H, W, 3) in [0, 1]; ``ao`` is None when ka = 0."""
        ...

    # -- fur direction and strand shading (furao.direction) --------------------------------

    def structure_products(self, plane: DeviceArray,
                           edge: str) -> tuple[DeviceArray, DeviceArray, DeviceArray]:
        """(gx², gx·gy, gy²) by Scharr's 3×3 gradient, y up (:mod:`furao.direction`)."""
        ...

    def orientation(self, jxx: DeviceArray, jxy: DeviceArray, jyy: DeviceArray) -> DeviceArray:
        """Smoothed structure tensor → (H, W, 2) of (strand angle θ, coherence)."""
        ...

    def strand_composite(
        self,
        albedo: DeviceArray,
        ao: DeviceArray | None,
        normals: DeviceArray,
        depth: DeviceArray,
        mask: DeviceArray | None,
        camera: Camera,
        phong: PhongComposite,
        direction: DeviceArray,
    ) -> DeviceArray:
        """The composite with a Kajiya–Kay highlight along the strands (ks > 0 only)."""
        ...


def z0_for(height_scale: float) -> float:
    """Depth of the texture plane's base (h = 0): the relief spans [1, 1 + s]."""
    return 1.0 + height_scale


def _camera(camera: object) -> Camera:
    """``camera`` checked; None is the texture view's orthographic 1-px camera."""
    if camera is None:
        return Camera.orthographic()
    if not isinstance(camera, Camera):
        raise FuraoError(f"camera must be a furao.Camera, got {type(camera).__name__}")
    return camera


class Backend:
    """The checked, user-facing stage API of one compute backend.

    Every stage method takes NumPy arrays (checked, converted, uploaded) or this backend's
    own device arrays (used as they are), and returns NumPy arrays unless ``to_numpy=False``.
    """

    def __init__(self, impl: ComputeBackend) -> None:
        self.impl = impl

    @property
    def name(self) -> str:
        return self.impl.name

    @property
    def precision(self) -> str:
        return self.impl.precision

    @property
    def dtype(self) -> np.dtype:
        return self.impl.dtype

    @property
    def device(self) -> str:
        return self.impl.device

    def __repr__(self) -> str:
        return f"<furao backend {self.name!r} ({self.precision}) on {self.device}>"

    # -- data movement -------------------------------------------------------------------

    def _put(self, host: np.ndarray | None) -> DeviceArray | None:
        return None if host is None else self.impl.to_device(host)

    def _native(self, obj: object) -> DeviceArray | None:
        return None if isinstance(obj, np.ndarray) else self.impl.from_native(obj)

    def _out(self, array: DeviceArray, to_numpy: bool) -> Any:
        return self.impl.to_numpy(array) if check_flag("Backend", "to_numpy", to_numpy) \
            else array

    def _plane(self, name: str, array: object) -> tuple[DeviceArray, tuple[int, int]]:
        native = self._native(array)
        if native is not None:
            return native, tuple(native.shape[:2])
        host = as_plane(name, array, self.dtype)
        return self.impl.to_device(host), host.shape

    def _field(self, name: str, array: object, shape: tuple[int, ...]) -> DeviceArray:
        native = self._native(array)
        if native is not None:
            if tuple(native.shape) != shape:
                raise FuraoError(f"{name} must have shape {shape}, got {tuple(native.shape)}")
            return native
        return self.impl.to_device(as_field(name, array, shape, self.dtype))

    # -- stages --------------------------------------------------------------------------

    def prepare_image(self, image: object, *, linear: bool = False) -> DeviceArray:
        """Check an image (see :func:`furao.validation.as_image`) and upload it."""
        linear = check_flag("Backend", "linear", linear)
        native = self._native(image)
        if native is not None:
            return native
        host = as_image(image, linear=linear)
        if host.dtype.kind == "f":
            host = host.astype(self.dtype, copy=False)
        return self.impl.to_device(np.ascontiguousarray(host))

    def lab(self, rgb_linear: object, *, linear: bool = True, to_numpy: bool = True) -> Any:
        """Linear RGB (H, W, 3) float → CIE L*a*b* (H, W, 3) (any image with ``linear=False``).

        With ``to_numpy=False`` the device pair (L* (H, W), a*b* (H, W, 2)) is returned.
        """
        dev = self.prepare_image(rgb_linear, linear=linear)
        lstar, ab = self.impl.lab(dev, linear=linear, lstar_only=False)
        if not check_flag("lab", "to_numpy", to_numpy):
            return lstar, ab
        return np.concatenate([self.impl.to_numpy(lstar)[..., None], self.impl.to_numpy(ab)],
                              axis=-1)

    def lstar(self, image: object, *, linear: bool = False, to_numpy: bool = True) -> Any:
        """Any supported image (uint8/16, sRGB or linear float) → L* (H, W), computing only Y."""
        dev = self.prepare_image(image, linear=linear)
        return self._out(self.impl.lab(dev, linear=linear, lstar_only=True)[0], to_numpy)

    def height(self, lstar: object, *, invert: bool = False, normalize: bool = False,
               to_numpy: bool = True) -> Any:
        """L* (H, W) → height h in [0, 1] (stage 3)."""
        invert = check_flag("height", "invert", invert)
        normalize = check_flag("height", "normalize", normalize)
        plane, _ = self._plane("lstar", lstar)
        return self._out(self.impl.height(plane, invert=invert, normalize=normalize), to_numpy)

    def blur(self, x: object, sigma: float, edge: Edge = "clamp", *,
             to_numpy: bool = True) -> Any:
        """Separable Gaussian of σ pixels (radius ceil(3σ)); σ = 0 returns the input."""
        sigma = check_sigma("blur", "sigma", sigma)
        check_choice("blur", "edge", edge, _EDGES)
        plane, _ = self._plane("x", x)
        out = plane if sigma == 0.0 else self.impl.blur(plane, gaussian_weights(sigma), edge)
        return self._out(out, to_numpy)

    def albedo(self, lstar_blurred: object, ab: object, *, to_numpy: bool = True) -> Any:
        """Blurred L* (H, W) with the photo's a*b* (H, W, 2) → linear RGB (H, W, 3)."""
        plane, shape = self._plane("lstar_blurred", lstar_blurred)
        ab_dev = self._field("ab", ab, (*shape, 2))
        return self._out(self.impl.albedo(plane, ab_dev), to_numpy)

    def texture_surface(self, height: object, height_scale: float, edge: Edge = "clamp", *,
                        to_numpy: bool = True) -> tuple[Any, Any]:
        """Height (H, W) → texture-view (depth, normals) for an orthographic, 1-px camera."""
        s = check_real("texture_surface", "height_scale", height_scale, lo=0.0,
                       hi=MAX_HEIGHT_SCALE)
        check_choice("texture_surface", "edge", edge, _EDGES)
        plane, _ = self._plane("height", height)
        depth, normals = self.impl.texture_surface(plane, height_scale=s, z0=z0_for(s), edge=edge)
        return self._out(depth, to_numpy), self._out(normals, to_numpy)

    def _surface(self, depth: object, normals: object, mask: object,
                 camera: Camera | None) -> tuple[DeviceArray, DeviceArray, DeviceArray | None,
                                                 Camera]:
        camera = _camera(camera)
        native = self._native(depth)
        if native is not None:
            shape = tuple(native.shape[:2])
            mask_dev = self._native(mask)
            if mask_dev is None:
                mask_dev = self._put(as_mask(mask, shape))
            return native, self._field("normals", normals, (*shape, 3)), mask_dev, camera
        depth_host = as_plane("depth", depth, self.dtype)
        shape = depth_host.shape
        mask_host = as_mask(mask, shape)
        live = depth_host if mask_host is None else depth_host[mask_host == 0]
        if live.size and float(live.min()) <= 0.0:
            raise FuraoError("depth must be > 0 on every unmasked pixel "
                             "(the camera looks along +z)")
        normals_dev = self._native(normals)
        if normals_dev is None:
            normals_dev = self.impl.to_device(
                as_normals("normals", normals, shape, self.dtype, mask_host))
        return self.impl.to_device(depth_host), normals_dev, self._put(mask_host), camera

    def ssao(self, depth: object, normals: object, params: SSAOParams | None = None,
             camera: Camera | None = None, mask: object = None, edge: Edge = "clamp", *,
             to_numpy: bool = True) -> Any:
        """Ambient occlusion A in [0, 1] (1 = open) over a surface, plus the box denoise."""
        params = SSAOParams() if params is None else params
        if not isinstance(params, SSAOParams):
            raise FuraoError(f"params must be furao.SSAOParams, got {type(params).__name__}")
        check_choice("ssao", "edge", edge, _EDGES)
        d, n, m, cam = self._surface(depth, normals, mask, camera)
        return self._out(self.run_ssao(d, n, m, cam, params, edge), to_numpy)

    def run_ssao(self, depth: DeviceArray, normals: DeviceArray, mask: DeviceArray | None,
                 camera: Camera, params: SSAOParams, edge: str) -> DeviceArray:
        """SSAO then the denoise, on device arrays already checked (the pipeline's entry)."""
        params = params.in_pixels(depth.shape[1], depth.shape[0],  # relative → pixels
                                  perspective=camera.is_perspective)
        ao = self.impl.ssao(depth, normals, mask, camera, params, samples_for(params), edge)
        return self.impl.denoise(ao, mask, params.blur) if params.denoises else ao

    def composite(self, albedo: object, ao: object, normals: object,
                  phong: PhongComposite | None = None, camera: Camera | None = None,
                  depth: object = None, mask: object = None, *, direction: object = None,
                  to_numpy: bool = True) -> Any:
        """Phong composite → sRGB (H, W, 3) float in [0, 1].

        ``depth`` is needed only for a perspective camera (the view direction); ``ao`` may be
        None when ``phong.ka == 0``; ``direction`` (H, W, 2) (see :mod:`furao.direction`) only
        for ``phong.specular == "kajiya-kay"`` with ``ks > 0``.
        """
        phong = PhongComposite() if phong is None else phong
        if not isinstance(phong, PhongComposite):
            raise FuraoError(f"phong must be furao.PhongComposite, got {type(phong).__name__}")
        camera = _camera(camera)
        alb = self._native(albedo)
        if alb is None:
            host = np.asarray(albedo)
            if host.ndim != 3 or host.shape[2] != 3:
                raise FuraoError(f"albedo must be H×W×3 linear RGB, got shape {host.shape}")
            alb = self.impl.to_device(as_field("albedo", host, host.shape, self.dtype))
        shape = tuple(alb.shape[:2])
        if depth is None:
            if camera.is_perspective:
                raise FuraoError("composite with a perspective camera needs depth")
            depth = np.ones(shape, dtype=self.dtype)
        d, n, m, cam = self._surface(depth, normals, mask, camera)
        ao_dev = None
        if phong.needs_ao:
            if ao is None:
                raise FuraoError("composite needs ao when phong.ka > 0")
            ao_dev = self._field("ao", ao, shape)
        if phong.strands:
            if direction is None:
                raise FuraoError("composite with specular='kajiya-kay' needs direction")
            dir_dev = self._field("direction", direction, (*shape, 2))
            return self._out(self.impl.strand_composite(alb, ao_dev, n, d, m, cam, phong,
                                                        dir_dev), to_numpy)
        return self._out(self.impl.composite(alb, ao_dev, n, d, m, cam, phong), to_numpy)

    def sample_uv(self, texture: object, uv: object, mask: object = None, *,
                  uv_scale: float = 1.0, to_numpy: bool = True) -> Any:
        """Bilinear wrap lookup of a (Ht, Wt[, C]) texture at uv (H, W, 2) → (H, W[, C])."""
        s = check_real("sample_uv", "uv_scale", uv_scale, lo=0.0, lo_open=True)
        tex = np.asarray(texture)
        grey = tex.ndim == 2
        tex = tex[..., None] if grey else tex
        if tex.ndim != 3 or not 1 <= tex.shape[2] <= 4:
            raise FuraoError(f"texture must be Ht×Wt or Ht×Wt×C (C <= 4), got {tex.shape}")
        tex = as_field("texture", tex, tex.shape, self.dtype)
        uv_host = np.asarray(uv)
        if uv_host.ndim != 3 or uv_host.shape[2] != 2:
            raise FuraoError(f"uv must be H×W×2, got shape {uv_host.shape}")
        uv_host = as_field("uv", uv_host, uv_host.shape, self.dtype)
        m = as_mask(mask, uv_host.shape[:2])
        out = self.impl.sample_uv(self.impl.to_device(tex), self.impl.to_device(uv_host),
                                  self._put(m), uv_scale=s)
        out = self._out(out, to_numpy)
        return out[..., 0] if grey and to_numpy else out

"""Shared pieces of the benchmarks: backend selection, test textures, surfaces, presets."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .. import backends
from ..backends.base import Backend, z0_for
from ..params import Camera, Edge, SSAOParams
from ..samples import fur
from ..sampling import samples_for
from ..validation import FuraoError

#: The paper's figures (GTX 1080, 1920×1080, N = 64), milliseconds.
PAPER_MS = {"lstar": 0.2822, "ssao": 3.6266}
PAPER_DEVICE = "NVIDIA GTX 1080 (paper)"
#: Full HD, the paper's frame size (width, height).
FULL_HD = (1920, 1080)
#: Kernel sizes of the error-against-time sweep.
SAMPLE_COUNTS = (4, 8, 16, 32, 64, 128, 256)
#: Edge addressing of the built-in (tileable) fur.
EDGE: Edge = "wrap"


def quiet_colour() -> Any:
    """Import colour-science without its import-time warnings (optional SciPy features)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour

    return colour


def select_backends(names: list[str] | None) -> list[Backend]:
    """The float32 backends to benchmark: ``names``, or every available one (fastest first)."""
    chosen = list(names) if names else backends.available("float32")
    if not chosen:
        raise FuraoError("no backend is available")
    return [backends.get(n, "float32") for n in chosen]


@lru_cache(maxsize=8)
def fur_image(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The built-in fur at (width, height): (sRGB uint8 image, true height), read-only."""
    sample = fur((width, height), seed)
    image, true = sample.image, sample.height
    image.setflags(write=False)
    true.setflags(write=False)
    return image, true


def tiled_fur(width: int, height: int, tile: int = 1024, seed: int = 0) -> np.ndarray:
    """A (height, width) sRGB image tiled from one tileable ``tile``² fur (for large sizes)."""
    image, _ = fur_image(tile, tile, seed)
    reps = (math.ceil(height / tile), math.ceil(width / tile), 1)
    return np.ascontiguousarray(np.tile(image, reps)[:height, :width])


def size_for_megapixels(mp: float, aspect: float = 16 / 9) -> tuple[int, int]:
    """(width, height) of about ``mp`` megapixels at ``aspect`` (width / height)."""
    height = max(8, round(math.sqrt(mp * 1e6 / aspect)))
    return max(8, round(height * aspect)), height


@dataclass
class DeviceScene:
    """One texture on one backend, as device arrays: image, L*, height, depth, normals."""

    backend: Backend
    image: Any
    lstar: Any
    height: Any
    depth: Any
    normals: Any
    height_scale: float

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.depth.shape[:2])


def device_scene(backend: Backend, image: np.ndarray, params: SSAOParams,
                 height: np.ndarray | None = None) -> DeviceScene:
    """Upload ``image`` and build its texture-view surface (height = L*/100, or ``height``)."""
    impl = backend.impl
    dev_image = backend.prepare_image(image)
    lstar, _ = impl.lab(dev_image, linear=False, lstar_only=True)
    if height is None:
        h = impl.height(lstar, invert=False, normalize=False)
    else:
        h = impl.to_device(np.ascontiguousarray(height, dtype=backend.dtype))
    s = float(params.in_pixels(image.shape[1], image.shape[0]).height_scale)  # relative → pixels
    depth, normals = impl.texture_surface(h, height_scale=s, z0=z0_for(s), edge=EDGE)
    impl.synchronize()
    return DeviceScene(backend, dev_image, lstar, h, depth, normals, s)


def run_ao(scene: DeviceScene, params: SSAOParams, denoise: bool = True) -> Any:
    """SSAO (and the box denoise when ``params.blur >= 2`` and ``denoise``) on device arrays."""
    impl = scene.backend.impl
    params = params.in_pixels(scene.shape[1], scene.shape[0])  # relative → pixels
    ao = impl.ssao(scene.depth, scene.normals, None, Camera.orthographic(), params,
                   samples_for(params), EDGE)
    if denoise and params.denoises:
        ao = impl.denoise(ao, None, params.blur)
    return ao


def error_stats(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """RMSE, mean signed error, mean |ΔA|, p99 and max |ΔA| of ``estimate`` − ``truth``, and
    their Pearson correlation (structure agreement regardless of bias; NaN if one is flat)."""
    est = np.asarray(estimate, dtype=np.float64).ravel()
    ref = np.asarray(truth, dtype=np.float64).ravel()
    diff = est - ref
    absd = np.abs(diff)
    flat = float(np.std(est)) == 0.0 or float(np.std(ref)) == 0.0
    corr = float("nan") if flat else float(np.corrcoef(est, ref)[0, 1])
    return {"rmse": float(np.sqrt(np.mean(diff * diff))), "mean": float(np.mean(diff)),
            "mean_abs": float(np.mean(absd)), "p99_abs": float(np.percentile(absd, 99)),
            "max_abs": float(np.max(absd)), "corr": corr}


def preset_label(method: str, samples: int) -> str:
    return f"{method} N={samples}"

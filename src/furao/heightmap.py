"""HeightMap: a fur texture and the options of its texture-space stages (SPEC stages 1–3).

The texture-space results (L*, a*b*, height, blurred L*, albedo) depend only on the image and
these options, so :func:`furao.render` computes them once per backend and keeps them on the
HeightMap for every later frame of the same texture.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .deshade import DESHADES
from .direction import DirectionOptions
from .io import read_image
from .params import EDGES, Edge, check_choice, check_flag, check_int, check_sigma
from .resources import check_pixels
from .validation import FuraoError, alpha_mask, as_image


@dataclass(frozen=True, eq=False)
class HeightMap:
    """A checked fur texture plus its texture-space options.

    Build one with :meth:`from_image` (a file) or :meth:`from_array` (an ndarray).
    """

    image: np.ndarray
    """The checked source, (H, W, C) uint8 / uint16 / float, read-only."""
    blur_sigma: float = 2.0
    """De-shading Gaussian σ in pixels: 0 (keeps L* as it is) or 0.001 .. 1024."""
    invert: bool = False
    """Use 1 − L*/100 as height (dark fur high)."""
    normalize: bool = False
    """Stretch the height map min–max to [0, 1] (a constant map stays as it is)."""
    edge: Edge = "clamp"
    """Addressing at the borders: "clamp", or "wrap" for tileable textures."""
    linear: bool = False
    """The image holds linear light instead of sRGB-encoded values (float input may then
    exceed 1; 8/16-bit input is read as linear 0..1)."""
    source: str | None = None
    """Where the image came from (a path), for reports."""
    direction_options: DirectionOptions = field(default_factory=DirectionOptions)
    """How the fur direction is estimated and edited (:mod:`furao.direction`)."""
    deshade: str = "blur"
    """De-shading: "blur" (albedo from the blurred L*) or "retinex" (the illumination divided
    out of the albedo; :mod:`furao.deshade`)."""
    deshade_height: bool = False
    """With "retinex", take the height from the de-shaded L* too."""
    illumination_sigma: float = 8.0
    """Retinex illumination scale s, pixels, > 0 .. 1024 (log Y is smoothed at s/4, s, 4s)."""
    _cache: dict[tuple[str, str], dict[str, Any]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    """Kept texture results per (backend, precision): each HeightMap has its own, empty at
    first, also after ``dataclasses.replace``, copying and pickling (device arrays are of
    one process)."""

    def __post_init__(self) -> None:
        o = "HeightMap"
        object.__setattr__(self, "blur_sigma", check_sigma(o, "blur_sigma", self.blur_sigma))
        check_choice(o, "edge", self.edge, EDGES)
        check_choice(o, "deshade", self.deshade, DESHADES)
        object.__setattr__(self, "illumination_sigma",
                           check_sigma(o, "illumination_sigma", self.illumination_sigma,
                                       zero=False))
        if not isinstance(self.direction_options, DirectionOptions):
            raise FuraoError(f"{o}.direction_options must be furao.DirectionOptions, got "
                             f"{type(self.direction_options).__name__}")
        if self.source is not None and not isinstance(self.source, str):
            raise FuraoError(f"{o}.source = {self.source!r} must be a str (where the image "
                             "came from) or None")
        for flag in ("invert", "normalize", "linear", "deshade_height"):
            object.__setattr__(self, flag, check_flag(o, flag, getattr(self, flag)))
        image = as_image(self.image, linear=self.linear)
        if not isinstance(self.image, (list, tuple)) and \
                np.may_share_memory(image, np.asarray(self.image)):
            image = image.copy()  # the caller's buffer (or a view of it) is not ours to keep
        image.setflags(write=False)
        object.__setattr__(self, "image", image)

    def __getstate__(self) -> dict[str, Any]:
        """Copies and pickles carry the texture and options, not the kept results."""
        return {k: v for k, v in self.__dict__.items() if k != "_cache"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state, _cache={})
        if isinstance(self.image, np.ndarray) and self.image.flags.writeable:
            self.image.setflags(write=False)  # a deep copy or an unpickled one is its own

    @classmethod
    def from_array(cls, image: object, *, blur_sigma: float = 2.0, invert: bool = False,
                   normalize: bool = False, edge: Edge = "clamp", linear: bool = False,
                   source: str | None = None) -> HeightMap:
        """From an (H, W) or (H, W, C) uint8 / uint16 / float array (C = 1..4, alpha last)."""
        return cls(image=image, blur_sigma=blur_sigma, invert=invert,  # type: ignore[arg-type]
                   normalize=normalize, edge=edge, linear=linear, source=source)

    @classmethod
    def from_image(cls, path: str | os.PathLike[str], *, blur_sigma: float = 2.0,
                   invert: bool = False, normalize: bool = False, edge: Edge = "clamp",
                   linear: bool | None = None, max_pixels: int | None = None) -> HeightMap:
        """From an image file (8/16-bit PNG, JPEG, TIFF, float TIFF / EXR; grey, RGB, alpha).

        ``linear`` None applies the rule: float files (32-bit TIFF, EXR) are scene-linear
        light, 8/16-bit files are sRGB-encoded. ``max_pixels`` caps the decoded size (default
        :data:`furao.resources.DEFAULT_MAX_PIXELS`), checked before decoding.
        """
        # options first: a bad option must not cost a decode
        check_sigma("HeightMap", "blur_sigma", blur_sigma)
        check_choice("HeightMap", "edge", edge, EDGES)
        image = read_image(path, max_pixels=max_pixels)
        if linear is None:
            linear = image.dtype.kind == "f"
        return cls.from_array(image, blur_sigma=blur_sigma, invert=invert,
                              normalize=normalize, edge=edge, linear=linear,
                              source=str(Path(path)))

    @classmethod
    def from_sample(cls, size: int | tuple[int, int] = 512, seed: int = 0, *,
                    blur_sigma: float = 2.0, edge: Edge = "wrap",
                    max_pixels: int | None = None) -> HeightMap:
        """The built-in procedural fur (:func:`furao.samples.fur`), tileable.

        ``size``: N (N × N) or (width, height), each 8 .. 16384; ``seed`` an integer >= 0.
        """
        from .samples import fur

        if isinstance(size, (tuple, list)) and len(size) == 2:
            width = check_int("HeightMap.from_sample", "width", size[0], lo=8, hi=16384)
            height = check_int("HeightMap.from_sample", "height", size[1], lo=8, hi=16384)
            size = (width, height)
        else:
            width = height = check_int("HeightMap.from_sample", "size", size, lo=8, hi=16384)
            size = width
        check_int("HeightMap.from_sample", "seed", seed, lo=0, hi=2**63 - 1)
        check_sigma("HeightMap", "blur_sigma", blur_sigma)
        check_pixels("the built-in fur", height, width, max_pixels)
        return cls.from_array(fur(size, seed).image, blur_sigma=blur_sigma, edge=edge,
                              source=f"built-in fur (size={size}, seed={seed})")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in pixels."""
        return int(self.image.shape[0]), int(self.image.shape[1])

    @property
    def mask(self) -> np.ndarray | None:
        """uint8 (H, W), 1 where alpha is 0 (no fur), or None when fully covered."""
        return alpha_mask(self.image)

    @property
    def direction(self) -> np.ndarray:
        """The (edited) fur direction field (H, W, 2): angle θ in [0, π), confidence; NumPy."""
        from .pipeline import render

        return render(self, outputs="direction", backend="numpy").outputs["direction"]

    def cache_for(self, backend: str, precision: str) -> dict[str, Any]:
        """The kept texture-space results of one backend (the pipeline fills it)."""
        return self._cache.setdefault((backend, precision), {})

    def clear_cache(self) -> None:
        """Forget every kept texture-space result."""
        self._cache.clear()

    def make_tileable(self, feather: float = 0.5) -> HeightMap:
        """A copy whose image tiles without visible seams (:func:`furao.tiling.make_tileable`),
        addressed with ``edge = "wrap"``."""
        from .tiling import make_tileable

        return self.with_options(image=make_tileable(self.image, feather), edge="wrap")

    def with_options(self, **changes: Any) -> HeightMap:
        """A copy with other options (and an empty cache)."""
        fields = {k: getattr(self, k) for k in
                  ("image", "blur_sigma", "invert", "normalize", "edge", "linear", "source",
                   "direction_options", "deshade", "deshade_height", "illumination_sigma")}
        unknown = set(changes) - set(fields)
        if unknown:
            raise FuraoError(f"HeightMap has no option(s) {', '.join(sorted(unknown))}")
        fields.update(changes)
        return HeightMap(**fields)

"""Engine-ready maps from a render: tangent-space normal, cavity, and channel packing.

Every map is a float array in [0, 1] (H, W) or (H, W, C), ready to be written as 8/16-bit
PNG or 32-bit float EXR/TIFF (:func:`furao.io.write_map`). Conventions (docs/maps.md):

- ``height``: h = L*/100 (as the height stage makes it), 0 low, 1 high.
- ``ao``: ambient visibility, 1 open, 0 fully occluded.
- ``albedo``: the de-shaded colour, ``composite``: the Phong image; both sRGB-encoded
  (:func:`file_values` makes them linear light for float files).
- ``normal``: tangent space, RGB = n·0.5 + 0.5 with +X right, +Y up (OpenGL) or down
  (DirectX), +Z out of the surface; a flat surface is (0.5, 0.5, 1.0).
- ``cavity``: 0.5 + 0.5·tanh(s·(h − G_σ∗h)/σ): 0.5 on planes, above 0.5 on ridges and
  bumps, below 0.5 in pits and gaps; for a sphere of radius R px it is 0.5 + 0.5·tanh(σ/R).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .params import Length, check_length, check_sigma
from .validation import FuraoError, as_field, as_plane

if TYPE_CHECKING:
    from .pipeline import HostArray, RenderResult

#: Every map a bake can write, in the default order.
MAP_NAMES: tuple[str, ...] = ("height", "ao", "albedo", "composite", "normal", "cavity", "panel",
                              "direction")
#: The maps a bake writes when none are named (the direction map is asked for by name).
DEFAULT_MAPS: tuple[str, ...] = MAP_NAMES[:-1]
#: The :func:`furao.render` outputs each map is made from.
MAP_NEEDS: dict[str, tuple[str, ...]] = {
    "height": ("height",), "ao": ("ao",), "albedo": ("albedo",), "composite": ("composite",),
    "normal": ("normals",), "cavity": ("height",), "panel": ("height", "ao", "composite"),
    "direction": ("direction",),
}
#: The maps each bake setting changes (a ``BakeSettings`` field; "ssao.height_scale" is the
#: SSAO's relief, which also shapes the normals and the cavity). A bake that makes none of a
#: setting's maps is the same whatever it holds: the CLI refuses such a flag, and the bake
#: digest leaves it out.
MAPS_OF_SETTING: dict[str, tuple[str, ...]] = {
    "phong": ("composite", "panel"),
    "blur_sigma": ("albedo", "composite", "panel"),
    "ssao": ("ao", "composite", "panel"),
    "ssao.height_scale": ("ao", "normal", "cavity", "composite", "panel"),
    "normal_y": ("normal",),
    "cavity_scale": ("cavity",),
}


def maps_reading(setting: str, *, ambient: bool = True) -> tuple[str, ...]:
    """The maps that bake setting ``setting`` (a key of :data:`MAPS_OF_SETTING`) changes;
    with ``ambient`` false (``ka = 0``) the composite has no ambient term and reads no SSAO
    (the panel still shows the AO)."""
    maps = MAPS_OF_SETTING[setting]
    return maps if ambient or setting != "ssao" else tuple(m for m in maps if m != "composite")


#: The maps that are pictures (sRGB-encoded in a PNG, linear light in a float file).
COLOUR_MAPS: tuple[str, ...] = ("albedo", "composite", "panel")
#: Channels of each map as make_maps makes it (a pack names one channel of a colour map).
MAP_CHANNELS: dict[str, int] = {"height": 1, "ao": 1, "cavity": 1, "albedo": 3, "composite": 3,
                                "normal": 3, "panel": 3, "direction": 3}
#: PNG bits per channel when none is asked for: heights and normals need 16.
DEFAULT_BITS: dict[str, int] = {"height": 16, "normal": 16}
NORMAL_Y: tuple[str, ...] = ("opengl", "directx")
#: Default cavity scale σ, pixels.
CAVITY_SCALE = 4.0
CHANNELS = "RGBA"


def normal_map(view_normals: np.ndarray, y: str = "opengl") -> np.ndarray:
    """Encode the texture view's normals (view space: x right, y down, z into the screen,
    facing the camera) as a tangent-space normal map in [0, 1].

    Tangent space has +X right, +Z out of the surface and +Y up the image ("opengl") or down
    it ("directx", the green channel flipped).
    """
    if y not in NORMAL_Y:
        raise FuraoError(f"normal convention {y!r} is unknown: use opengl or directx")
    n = np.asarray(view_normals)
    if n.ndim != 3 or n.shape[2] != 3:
        raise FuraoError(f"normals must be (H, W, 3), got shape {n.shape}")
    n = as_field("normals", n, n.shape, np.dtype(np.float64))
    green = -n[..., 1] if y == "opengl" else n[..., 1]
    tangent = np.stack([n[..., 0], green, -n[..., 2]], axis=-1)
    return np.clip(tangent * 0.5 + 0.5, 0.0, 1.0)


def decode_normal_map(encoded: np.ndarray, y: str = "opengl") -> np.ndarray:
    """The unit tangent-space normals (OpenGL axes) of an encoded normal map in [0, 1]."""
    n = np.asarray(encoded, dtype=np.float64)[..., :3] * 2.0 - 1.0
    if y == "directx":
        n[..., 1] = -n[..., 1]
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def cavity_map(height: np.ndarray, height_scale: float | Length | str,
               scale: float = CAVITY_SCALE, edge: str = "clamp") -> np.ndarray:
    """Local convexity of the relief at scale σ = ``scale`` px, in (0, 1), 0.5 where flat.

    0.5 + 0.5·tanh(s·(h − G_σ∗h)/σ): the relief s·h (px) above the Gaussian mean of its
    neighbourhood, per pixel of that neighbourhood's size; planes (of any tilt) give 0.5.
    ``height_scale`` s is in pixels, or a :class:`~furao.Length` (or ``"9.4%"``) of the height
    map's shorter side, as :class:`~furao.SSAOParams` takes it.
    """
    from . import backends

    scale = check_sigma("cavity_map", "scale", scale, zero=False)
    h = as_plane("height", height, np.dtype(np.float64))
    length = check_length("cavity_map", "height_scale", height_scale, lo_open=False)
    s = length.pixels(h.shape[1], h.shape[0]) if isinstance(length, Length) else length
    mean = backends.get("numpy", "float64").blur(h, float(scale), edge)  # type: ignore[arg-type]
    return 0.5 + 0.5 * np.tanh(s * (h - mean) / scale)


@dataclass(frozen=True)
class Pack:
    """One packed file: which map (or constant) fills each channel (see :func:`parse_pack`;
    checked on construction, so a bad pack fails before any image is rendered)."""

    filename: str
    channels: tuple[tuple[str, str], ...]
    """(channel letter, source) pairs, e.g. ("R", "ao"), ("G", "normal.g"), ("A", "1")."""

    def __post_init__(self) -> None:
        from .io import map_format

        if not isinstance(self.filename, str) or not self.filename.strip():
            raise FuraoError(f"a pack's file name must be a non-empty str, got "
                             f"{self.filename!r}")
        try:
            pairs = [(str(letter), str(source)) for letter, source in self.channels]
        except (TypeError, ValueError):
            raise FuraoError(f"pack {self.filename}: channels must be (letter, source) "
                             "pairs") from None
        spec = self.spec
        letters = [letter for letter, _ in pairs]
        for letter, source in pairs:
            if letter not in CHANNELS or not source:
                raise FuraoError(f"--pack {spec!r}: bad channel {letter}:{source} (use R:, G:, "
                                 "B: or A:)")
            if letters.count(letter) > 1:
                raise FuraoError(f"--pack {spec!r}: channel {letter} is given twice")
            _check_source(spec, source)
        if all(_is_number(source) for _, source in pairs):
            raise FuraoError(f"--pack {spec!r}: every channel is a constant; name a map")
        map_format(self.filename)
        object.__setattr__(self, "channels", tuple(sorted(
            pairs, key=lambda pair: CHANNELS.index(pair[0]))))

    @property
    def spec(self) -> str:
        """``FILE=R:src,…`` as ``--pack`` takes it."""
        return f"{self.filename}=" + ",".join(f"{c}:{s}" for c, s in self.channels)

    @property
    def maps(self) -> tuple[str, ...]:
        """The maps this pack reads."""
        names = (src.split(".")[0] for _, src in self.channels if not _is_number(src))
        return tuple(dict.fromkeys(names))


def _is_number(text: str) -> bool:
    return re.fullmatch(r"[0-9]*\.?[0-9]+", text) is not None


def _check_source(spec: str, source: str) -> None:
    """A pack source: a grey map, one channel of a colour map, or a constant in [0, 1]."""
    base, _, part = source.partition(".")
    if _is_number(source):
        if float(source) > 1.0:
            raise FuraoError(f"--pack {spec!r}: constant {source} must be in [0, 1]")
        return
    if base not in MAP_NAMES or base == "panel" or (part and part not in "rgba") or \
            len(part) > 1:
        raise FuraoError(f"--pack {spec!r}: unknown source {source!r} (use one of "
                         + ", ".join(m for m in MAP_NAMES if m != "panel")
                         + ", map.r|g|b for a colour map's channel, or a number)")
    if MAP_CHANNELS[base] == 1 and part:
        raise FuraoError(f"--pack {spec!r}: {base} has one channel, use {base!r}")
    if MAP_CHANNELS[base] > 1 and not part:
        raise FuraoError(f"--pack {spec!r}: {base} has {MAP_CHANNELS[base]} channels, "
                         f"name one ({base}.r, {base}.g, …)")
    if part and "rgba".index(part) >= MAP_CHANNELS[base]:
        raise FuraoError(f"--pack {spec!r}: {base} has no channel {part}")


def parse_pack(spec: str) -> Pack:
    """Parse ``FILE=R:ao,G:cavity,B:height`` (sources: a map, ``map.r|g|b`` for one
    channel of a colour map, or a constant in [0, 1]); channels R, G, B, A in any subset."""
    if not isinstance(spec, str):
        raise FuraoError(f"a pack must be a str FILE=R:map,G:map,…, got {type(spec).__name__}")
    name, sep, body = spec.partition("=")
    if not sep or not name.strip() or not body.strip():
        raise FuraoError(f"--pack {spec!r}: expected FILE=R:map,G:map,…")
    pairs: list[tuple[str, str]] = []
    for item in body.split(","):
        letter, colon, source = (part.strip() for part in item.partition(":"))
        if not colon or letter.upper() not in CHANNELS or not source:
            raise FuraoError(f"--pack {spec!r}: bad channel {item!r} (use R:, G:, B: or A:)")
        pairs.append((letter.upper(), source))
    return Pack(filename=name.strip(), channels=tuple(pairs))


def _channel(maps: Mapping[str, np.ndarray], source: str, shape: tuple[int, int]) -> np.ndarray:
    if _is_number(source):
        return np.full(shape, float(source))
    base, _, part = source.partition(".")
    data = np.asarray(maps[base], dtype=np.float64)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim == 2:
        if part:
            raise FuraoError(f"pack source {source!r}: {base} has one channel, use {base!r}")
        return data
    if not part:
        raise FuraoError(f"pack source {source!r}: {base} has {data.shape[2]} channels, name "
                         f"one ({base}.r, {base}.g, …)")
    index = "rgba".index(part)
    if index >= data.shape[2]:
        raise FuraoError(f"pack source {source!r}: {base} has no channel {part}")
    return data[..., index]


def pack_channels(pack: Pack, maps: Mapping[str, np.ndarray]) -> np.ndarray:
    """The (H, W, 3) or (H, W, 4) float image of ``pack`` from the maps it reads.

    Channels not named are 0; the result has alpha only when A is named.
    """
    first = np.asarray(maps[pack.maps[0]]) if pack.maps else None
    if first is None:
        raise FuraoError(f"pack {pack.filename}: every channel is a constant; name a map")
    shape = (int(first.shape[0]), int(first.shape[1]))
    planes = {letter: _channel(maps, src, shape) for letter, src in pack.channels}
    count = 4 if "A" in planes else 3
    out = np.zeros((*shape, count))
    for letter, plane in planes.items():
        out[..., CHANNELS.index(letter)] = plane
    return out


def file_values(name: str, image: np.ndarray, fmt: str) -> np.ndarray:
    """What a file of format ``fmt`` ("png", "exr", "tiff") holds for map ``name`` of
    :func:`make_maps`: colour maps become linear light in float files, as engines read
    EXR and float TIFF; a PNG, and every data map, holds the values as they are."""
    if fmt == "png" or name not in COLOUR_MAPS:
        return image
    from .colour import srgb_decode

    return srgb_decode(np.clip(image, 0.0, 1.0))


def make_maps(result: RenderResult[HostArray], names: tuple[str, ...], *, image: np.ndarray,
              height_scale: float, edge: str, normal_y: str = "opengl",
              cavity_scale: float = CAVITY_SCALE, ao_label: str = "AO",
              linear: bool = False) -> dict[str, np.ndarray]:
    """Every map in ``names`` as float [0, 1] from a render that produced their
    :data:`MAP_NEEDS`; ``image`` is the source texture (for the panel), ``linear`` whether
    it holds linear light (the HeightMap's)."""
    from .panel import panel, texture_tile
    from .pipeline import as_display

    unknown = [n for n in names if n not in MAP_NAMES]
    if unknown:
        raise FuraoError(f"unknown map(s) {', '.join(map(repr, unknown))}: use "
                         + ", ".join(MAP_NAMES))
    maps: dict[str, np.ndarray] = {}
    for name in names:
        if name in ("height", "ao", "albedo", "composite"):
            maps[name] = as_display(result, name)
        elif name == "normal":
            maps[name] = normal_map(result.outputs["normals"], normal_y)
        elif name == "cavity":
            maps[name] = cavity_map(result.outputs["height"], height_scale, cavity_scale, edge)
        elif name == "direction":
            from .direction import field_to_flow

            maps[name] = field_to_flow(result.outputs["direction"])
        else:
            maps[name] = panel([("texture", texture_tile(image, linear=linear)),
                                ("height (L*)", as_display(result, "height")),
                                (ao_label, as_display(result, "ao")),
                                ("composite", as_display(result, "composite"))]) / 255.0
    return maps

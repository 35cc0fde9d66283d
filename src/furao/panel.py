"""Side-by-side labelled panels of maps (the paper's Figure 4 layout)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .colour import srgb_encode
from .io import quantize
from .validation import alpha_mask

#: Height of the label strip above each tile, pixels.
LABEL_HEIGHT = 28
GAP = 6


def _to_rgb8(image: np.ndarray) -> Image.Image:
    data = quantize(np.asarray(image), 8)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim == 2:
        return Image.fromarray(data, "L").convert("RGB")
    if data.shape[2] == 2:
        data = np.repeat(data[..., :1], 3, axis=2)
    return Image.fromarray(np.ascontiguousarray(data[..., :3]), "RGB")


def texture_tile(image: np.ndarray, *, linear: bool = False) -> np.ndarray:
    """A checked source image (uint8 / uint16 / float, (H, W, C)) as the float [0, 1]
    picture a panel or a screen shows (float32 from 8/16-bit input, else the input's float):
    RGB (H, W, 3), or grey (H, W).

    ``linear`` (the HeightMap's): the values are linear light, sRGB-encoded here (above 1
    clipped), as the albedo and composite are shown. Pixels of alpha 0 (no fur) are black,
    as in the composite; alpha is dropped.
    """
    texture = np.asarray(image)
    colour = texture[..., :3] if texture.shape[2] >= 3 else texture[..., 0]
    if colour.dtype.kind == "u":
        colour = np.multiply(colour, 1.0 / (255.0 if colour.dtype == np.uint8 else 65535.0),
                             dtype=np.float32)
    if linear:
        colour = srgb_encode(np.clip(colour, 0.0, 1.0)).astype(colour.dtype)
    mask = alpha_mask(texture)
    if mask is not None:
        colour = np.where((mask if colour.ndim == 2 else mask[..., None]) != 0,
                          colour.dtype.type(0), colour)
    return colour


def panel(tiles: Sequence[tuple[str, np.ndarray]], *, tile_width: int | None = None,
          background: tuple[int, int, int] = (24, 24, 24)) -> np.ndarray:
    """Lay out (label, image) pairs left to right with labels above; returns uint8 RGB.

    Images are float [0, 1] or uint8/uint16, grey or RGB; each is scaled to ``tile_width``
    (default: the first image's width, at most 512 px).
    """
    if not tiles:
        raise ValueError("panel needs at least one tile")
    pictures = [_to_rgb8(img) for _, img in tiles]
    width = tile_width or min(pictures[0].width, 512)
    scaled = [p.resize((width, max(1, round(p.height * width / p.width))), Image.Resampling.LANCZOS)
              for p in pictures]
    height = max(p.height for p in scaled)
    out = Image.new("RGB", (len(scaled) * width + (len(scaled) + 1) * GAP,
                            height + LABEL_HEIGHT + 2 * GAP), background)
    draw = ImageDraw.Draw(out)
    font = ImageFont.load_default(size=18)
    for k, ((label, _), picture) in enumerate(zip(tiles, scaled, strict=True)):
        x = GAP + k * (width + GAP)
        draw.text((x + 4, GAP), label, fill=(235, 235, 235), font=font)
        out.paste(picture, (x, GAP + LABEL_HEIGHT))
    return np.asarray(out)

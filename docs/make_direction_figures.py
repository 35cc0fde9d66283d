"""Regenerate the direction, strand-shading and de-shading pictures of docs/algorithm.md.

    python docs/make_direction_figures.py     # writes docs/images/{direction,combing,
                                              #   strands,retinex}.png (NumPy backend)

The real fur photograph is scikit-image's ``data.chelsea()`` (a cat).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import furao
from furao import Comb, DirectionOptions, PhongComposite
from furao.colour import srgb_encode
from furao.io import write_png
from furao.panel import panel
from furao.samples import fur, lit_fur

HERE = Path(__file__).resolve().parent / "images"
SIZE = 320
#: A light from the upper left, grazing enough for the strand highlight to read.
LIGHT = (-0.5, -0.55, -0.67)


def _cat() -> np.ndarray:
    from skimage import data

    return data.chelsea()


def _flow(field: np.ndarray) -> np.ndarray:
    """A picture of a direction field: hue = θ over a half turn (θ and θ + π look the same,
    unlike the flow-map file, whose sign convention breaks at horizontal strands), value =
    confidence."""
    from matplotlib.colors import hsv_to_rgb

    hue = np.mod(field[..., 0], math.pi) / math.pi
    value = 0.2 + 0.8 * np.clip(field[..., 1], 0.0, 1.0)
    return hsv_to_rgb(np.stack([hue, np.full_like(hue, 0.75), value], axis=-1))


def direction_figure() -> None:
    sample = fur(SIZE, seed=0)
    hm = furao.HeightMap.from_array(sample.image, edge="wrap")
    est = hm.direction
    true = np.stack([np.nan_to_num(sample.direction, nan=0.0),
                     np.isfinite(sample.direction).astype(np.float64)], axis=-1)
    cat = furao.HeightMap.from_array(_cat())
    write_png(HERE / "direction.png", panel(tile_width=280, tiles=[
        ("built-in fur", sample.image / 255.0),
        ("estimated direction", _flow(est)),
        ("true strand direction", _flow(true)),
        ("cat (scikit-image)", _cat() / 255.0),
        ("its estimated direction", _flow(cat.direction))]))


def combing_figure() -> None:
    cat = furao.HeightMap.from_array(_cat())
    h, w = cat.shape
    combs = (Comb(points=((40.0, 60.0), (200.0, 240.0)), radius=50.0),
             Comb(points=((300.0, 40.0), (430.0, 200.0)), radius=60.0, angle=0.0))
    edits = [("estimate", DirectionOptions()),
             ("rotated 60°", DirectionOptions(rotation=60.0)),
             ("two comb strokes", DirectionOptions(combs=combs))]
    phong = PhongComposite(ka=0.55, kd=0.45, ks=0.3, shininess=8.0, light_dir=LIGHT,
                           specular="kajiya-kay")
    ssao = furao.SSAOParams(samples=32)
    tiles = []
    for label, opts in edits:
        hm = cat.with_options(direction_options=opts, deshade="retinex")
        res = furao.render(hm, ssao, phong, outputs=("direction", "composite"),
                           backend="numpy")
        tiles += [(f"{label}: direction", _flow(res.direction)),
                  (f"{label}: Kajiya-Kay", res.composite)]
    write_png(HERE / "combing.png", _grid(tiles, 2))


def _grid(tiles: list[tuple[str, np.ndarray]], rows_of: int) -> np.ndarray:
    """Panels of ``rows_of`` tiles each, stacked."""
    rows = [panel(tiles[i:i + rows_of], tile_width=300) for i in range(0, len(tiles), rows_of)]
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=24)
            for r in rows]
    return np.concatenate(rows, axis=0)


def strands_figure() -> None:
    ssao = furao.SSAOParams(samples=32)
    tiles = []
    for name, hm in (("built-in fur", furao.HeightMap.from_sample(SIZE, seed=0)),
                     ("cat photo", furao.HeightMap.from_array(_cat()).with_options(
                         deshade="retinex"))):
        for spec in ("phong", "kajiya-kay"):
            phong = PhongComposite(ka=0.55, kd=0.45, ks=0.3, shininess=8.0, light_dir=LIGHT,
                                   specular=spec)
            res = furao.render(hm, ssao, phong, outputs="composite", backend="numpy")
            tiles.append((f"{name}: {spec}", res.composite))
    write_png(HERE / "strands.png", _grid(tiles, 2))


def retinex_figure() -> None:
    lit = lit_fur(SIZE, seed=0)
    hm = furao.HeightMap.from_array(lit.image, edge="wrap")
    blur = furao.render(hm, outputs="albedo", backend="numpy").albedo
    retinex = furao.render(hm.with_options(deshade="retinex"), outputs="albedo",
                           backend="numpy").albedo
    cat = furao.HeightMap.from_array(_cat())
    cat_blur = furao.render(cat, outputs="albedo", backend="numpy").albedo
    cat_retinex = furao.render(cat.with_options(deshade="retinex"), outputs="albedo",
                               backend="numpy").albedo

    def show(rgb: np.ndarray) -> np.ndarray:
        return np.clip(srgb_encode(np.asarray(rgb, np.float64)), 0.0, 1.0)

    write_png(HERE / "retinex.png", _grid([
        ("lit fur (gradient, shadow)", lit.image / 255.0),
        ("blur albedo (sigma 2)", show(blur)), ("Retinex albedo", show(retinex)),
        ("true albedo", show(lit.fur.albedo)),
        ("cat photo", _cat() / 255.0), ("blur albedo", show(cat_blur)),
        ("Retinex albedo", show(cat_retinex)),
        ("its illumination (x0.5)", np.repeat(np.clip(0.5 * furao.deshade.illumination(
            furao.backends.get("numpy", "float64").lstar(_cat()), 8.0, "clamp"), 0, 1)[..., None],
            3, axis=2))], 4))


def main() -> None:
    HERE.mkdir(exist_ok=True)
    direction_figure()
    combing_figure()
    strands_figure()
    retinex_figure()
    print(f"wrote {HERE}/direction.png, combing.png, strands.png, retinex.png")


if __name__ == "__main__":
    main()

"""Figures of docs/maps.md: every map of one bake, and make-tileable before/after.

    python docs/make_maps_figures.py        # writes docs/images/maps.png, tileable.png
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import furao
from furao.io import write_png
from furao.maps import make_maps, normal_map, pack_channels, parse_pack
from furao.panel import panel
from furao.tiling import make_tileable

OUT = Path(__file__).parent / "images"


def maps_figure(size: int = 192) -> Path:
    hm = furao.HeightMap.from_sample(size, 0)
    ssao = furao.SSAOParams()
    result = furao.render(hm, ssao=ssao, backend="numpy",
                          outputs=("height", "ao", "albedo", "composite", "normals"))
    maps = make_maps(result, ("height", "ao", "albedo", "composite", "normal", "cavity"),
                     image=hm.image, height_scale=ssao.height_scale, edge=hm.edge)
    directx = normal_map(result.outputs["normals"], "directx")
    orm = pack_channels(parse_pack("orm.png=R:ao,G:cavity,B:height"), maps)
    tiles = [("height", maps["height"]), ("ao", maps["ao"]), ("albedo", maps["albedo"]),
             ("composite", maps["composite"]), ("normal (OpenGL)", maps["normal"]),
             ("normal (DirectX)", directx), ("cavity (sigma 4 px)", maps["cavity"]),
             ("pack R:ao G:cav B:height", orm)]
    top, bottom = panel(tiles[:4]), panel(tiles[4:])
    return write_png(OUT / "maps.png", np.concatenate([top, bottom], axis=0))


def tileable_figure(size: int = 128) -> Path:
    source = furao.samples.fur(size + 48, 1).image.astype(np.float64)
    yy, xx = np.mgrid[0:size, 0:size] / size
    photo = source[20:20 + size, 30:30 + size] * ((0.6 + 0.4 * xx) * (0.7 + 0.3 * yy))[..., None]
    photo = np.clip(np.rint(photo), 0, 255).astype(np.uint8)
    tiled = make_tileable(photo)
    return write_png(OUT / "tileable.png", panel([
        ("photo, tiled 2x2", np.tile(photo, (2, 2, 1)) / 255.0),
        ("make-tileable, tiled 2x2", np.tile(tiled, (2, 2, 1)) / 255.0)]))


if __name__ == "__main__":
    print(maps_figure(), tileable_figure())

"""Regenerate the pictures of README.md and docs/algorithm.md from the built-in fur.

    python docs/make_figures.py            # writes docs/images/*.png (NumPy backend)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import furao
from furao.io import write_png
from furao.panel import panel
from furao.pipeline import as_display
from furao.samples import fur

HERE = Path(__file__).resolve().parent / "images"
SIZE = 320


def main() -> None:
    sample = fur(SIZE, seed=0)
    hm = furao.HeightMap.from_array(sample.image, edge="wrap", source="built-in fur")
    outputs = ("lstar", "height", "lstar_blurred", "albedo", "ao", "composite")
    res = furao.render(hm, outputs=outputs, backend="numpy")
    texture = sample.image / 255.0
    write_png(HERE / "panel.png", panel([
        ("texture", texture), ("height (L*)", as_display(res, "height")),
        ("AO (hemisphere, N=64)", as_display(res, "ao")),
        ("composite", as_display(res, "composite"))]))
    write_png(HERE / "deshading.png", panel([
        ("L* (shading baked in)", as_display(res, "lstar")),
        ("blurred L*, σ = 2", as_display(res, "lstar_blurred")),
        ("de-shaded albedo", as_display(res, "albedo")),
        ("true height (synthetic)", sample.height)]))
    tiles = []
    for method in ("hemisphere", "sao"):
        for blur in (0, 4):
            r = furao.render(hm, furao.SSAOParams(method=method, blur=blur), outputs=("ao",),
                             backend="numpy")
            tiles.append((f"{method}, blur {blur}", as_display(r, "ao")))
    write_png(HERE / "estimators.png", panel(tiles))
    tiles = []
    for scale, radius in ((8.0, 6.0), (24.0, 12.0), (48.0, 24.0)):
        r = furao.render(hm, furao.SSAOParams(height_scale=scale, radius=radius),
                         outputs=("composite",), backend="numpy")
        tiles.append((f"s = {scale:g}, R = {radius:g}", as_display(r, "composite")))
    r = furao.render(hm, furao.SSAOParams(), furao.PhongComposite(ks=0.35, shininess=24.0),
                     outputs=("composite",), backend="numpy")
    tiles.append(("defaults + specular", as_display(r, "composite")))
    write_png(HERE / "parameters.png", panel(tiles))
    print("wrote", ", ".join(p.name for p in sorted(HERE.glob("*.png"))))
    corr = np.corrcoef(res.height.ravel(), sample.height.ravel())[0, 1]
    print(f"L*-height vs true height: Pearson r = {corr:.3f}")


if __name__ == "__main__":
    main()

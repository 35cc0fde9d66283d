"""Is the default AO visible? Mean |composite(AO) − composite(A = 1)| in 8-bit sRGB units.

Renders, with the default SSAOParams and PhongComposite, the built-in fur at 512 and 2048 px
and the real fur photographs found in installed packages (scikit-image's cat ``chelsea``,
whole and over the fur region of that render), once with the default estimator and once
with the paper's hemisphere estimator (same defaults otherwise), and compares each composite
with the composite of the same maps with A = 1. Writes horizon_visibility.json to --out and, with
--figure, the picture texture | height | AO | composite (horizon beside hemisphere).

    PYTHONPATH=src python benchmarks/horizon_visibility.py --out DIR [--figure PNG]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

import furao
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json
from furao.io import write_png
from furao.panel import panel
from furao.pipeline import as_display

Region = tuple[slice, slice] | None
#: The cat's fur in chelsea (rows, columns): its back, no background.
CHELSEA_FUR = (slice(150, 270), slice(60, 260))


def images() -> list[tuple[str, furao.HeightMap, Region]]:
    found: list[tuple[str, furao.HeightMap, Region]] = [
        (f"built-in fur {n} px", furao.HeightMap.from_sample(n, 0, edge="wrap"), None)
        for n in (512, 2048)]
    try:
        from skimage import data

        cat = furao.HeightMap.from_array(data.chelsea())
        found.append(("chelsea (cat photo, 451 x 300)", cat, None))
        found.append(("chelsea, its fur region (200 x 120)", cat, CHELSEA_FUR))
    except ImportError:
        pass
    return found


def visibility(hm: furao.HeightMap, params: furao.SSAOParams, be: furao.backends.Backend,
               region: Region = None) -> tuple[float, dict[str, np.ndarray]]:
    """(mean |Δ| in 8-bit units over ``region``, the maps) of one render against the same
    with A = 1."""
    phong = furao.PhongComposite()
    r = furao.render(hm, params, phong, outputs=("height", "albedo", "normals", "ao",
                                                 "composite"), backend=be)
    ones = be.composite(r.albedo, np.ones_like(r.ao), r.normals, phong)
    delta = np.abs(np.asarray(r.composite, np.float64) - ones) * 255.0
    maps = {k: as_display(r, k) for k in ("height", "ao", "composite")}
    if region is not None:
        delta = delta[region]
        maps = {k: v[region] for k, v in maps.items()}
    return float(delta.mean()), maps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="warp:cpu")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--figure", type=Path, default=None)
    args = ap.parse_args()
    load0 = load_average()
    be = furao.backends.get(args.backend)
    default = furao.SSAOParams()
    rows, rows_fig = [], []
    for name, hm, region in images():
        entry = {"image": name, "size": list(hm.shape),
                 "region": None if region is None else [[r.start, r.stop] for r in region]}
        for label, params in (("default (horizon)", default),
                              ("hemisphere, same defaults", replace(default,
                                                                    method="hemisphere"))):
            value, maps = visibility(hm, params, be, region)
            entry[label] = value
            entry[f"{label} mean A"] = float(np.mean(maps["ao"]))
            if hm.shape[0] <= 512 and region is None and args.figure is not None:
                rows_fig.append((name, label, hm, maps))
            print(f"{name:32s} {label:28s} mean |Δ| {value:5.2f}/255  mean A "
                  f"{np.mean(maps['ao']):.3f}", flush=True)
        rows.append(entry)
    write_json(args.out / "horizon_visibility.json",
               {"benchmark": "horizon_visibility", "machine": machine(load0),
                "backend": backend_info(be), "ssao": str(default),
                "phong": str(furao.PhongComposite()),
                "measure": "mean |composite(AO) − composite(A = 1)| × 255, sRGB", "rows": rows})
    if args.figure is not None:
        write_figure(rows_fig, args.figure)
    return 0


def write_figure(rows: list[tuple[str, str, furao.HeightMap, dict[str, np.ndarray]]],
                 path: Path) -> None:
    """One strip per image: texture | height | AO and composite of both estimators."""
    strips = []
    by_image: dict[str, list[tuple[str, dict[str, np.ndarray], furao.HeightMap]]] = {}
    for name, label, hm, maps in rows:
        by_image.setdefault(name, []).append((label, maps, hm))
    for name, entries in by_image.items():
        hm = entries[0][2]
        texture = np.asarray(hm.image)[..., :3].astype(np.float64) / 255.0
        tiles = [(name, texture), ("height = L*/100", entries[0][1]["height"])]
        for label, maps, _ in entries:
            short = label.split(",")[0].replace("default (horizon)", "horizon S=2 M=16")
            tiles += [(f"AO {short}", maps["ao"]), (f"composite {short}", maps["composite"])]
        strips.append(panel(tiles, tile_width=300))
    width = max(s.shape[1] for s in strips)
    picture = np.concatenate([np.pad(s, ((0, 0), (0, width - s.shape[1]), (0, 0)))
                              for s in strips], axis=0)
    write_png(path, picture.astype(np.float64) / 255.0)


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

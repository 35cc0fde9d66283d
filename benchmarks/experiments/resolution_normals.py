"""Is the normals' footprint what keeps a photo's AO from being resolution-independent?

``benchmarks/horizon_resolution.py`` found the cat photo's enlarged AO darker even on the
same (bilinear) surface, and suspected the normals: SPEC's central differences span ±1 px
at any size, so the smaller image's normal averages the slope over FACTOR² of the larger
image's pixels. This study renders each image at its smaller size as the product does, and
the bilinearly enlarged image's AO twice on the same depth: with the product's normals and
with normals from central differences over ±FACTOR px (the smaller image's footprint). It
compares both to the smaller image's AO as horizon_resolution.py does (``box``: the larger
AO box-averaged to the smaller size; ``tile``: both box-averaged to a quarter of it).

Writes ``resolution_normals.json`` to --out.

    PYTHONPATH=src python benchmarks/experiments/resolution_normals.py --out DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

import furao
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json

sys.path.insert(0, str(Path(__file__).parents[1]))
from horizon_resolution import box_down, enlarged, estimators, photos  # noqa: E402


def wide_normals(height: np.ndarray, height_scale: float, step: int) -> np.ndarray:
    """SPEC stage 4's normals (−s·∂h/∂x, −s·∂h/∂y, −1), normalised, with the derivatives
    taken over ±``step`` px (clamped at the border, where the span shrinks)."""
    h, w = height.shape
    xs, ys = np.arange(w), np.arange(h)
    xp, xm = np.minimum(xs + step, w - 1), np.maximum(xs - step, 0)
    yp, ym = np.minimum(ys + step, h - 1), np.maximum(ys - step, 0)
    dx = (height[:, xp] - height[:, xm]) / (xp - xm)[None, :]
    dy = (height[yp, :] - height[ym, :]) / (yp - ym)[:, None]
    n = np.dstack([-height_scale * dx, -height_scale * dy, -np.ones_like(dx)])
    return n / np.linalg.norm(n, axis=2, keepdims=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", type=int, default=512)
    ap.add_argument("--factor", type=int, default=8)
    ap.add_argument("--backend", default="opencl:pocl")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    load0 = load_average()
    be = furao.backends.get(args.backend)
    rows: list[dict[str, Any]] = []
    for name, low in photos(args.low).items():
        high = enlarged(low, args.factor, "bilinear")
        for label, params in estimators().items():
            a_low = furao.render(furao.HeightMap.from_array(low), params, outputs=("ao",),
                                 backend=be).ao.astype(np.float64)
            r = furao.render(furao.HeightMap.from_array(high), params,
                             outputs=("height", "depth", "normals"), backend=be)
            p = params.in_pixels(high.shape[1], high.shape[0])
            depth = np.asarray(r.outputs["depth"], np.float32)
            normals = {
                "product (±1 px)": np.asarray(r.outputs["normals"], np.float32),
                f"±{args.factor} px": wide_normals(np.asarray(r.outputs["height"], np.float64),
                                                   p.height_scale, args.factor)}
            tile = (a_low.shape[0] // 4, a_low.shape[1] // 4)
            for kind, n in normals.items():
                a_high = np.asarray(be.ssao(depth, n.astype(np.float32), p), np.float64)
                row = {"image": name, "estimator": label, "normals": kind,
                       "mean_abs_diff_box":
                           float(np.abs(box_down(a_high, a_low.shape) - a_low).mean()),
                       "mean_abs_diff_tile":
                           float(np.abs(box_down(a_high, tile) - box_down(a_low, tile)).mean()),
                       "mean_a_low": float(a_low.mean()), "mean_a_high": float(a_high.mean())}
                rows.append(row)
                print(f"{name[:24]:24s} {label:18s} {kind:16s} box "
                      f"{row['mean_abs_diff_box']:.4f} tile {row['mean_abs_diff_tile']:.4f} "
                      f"mean A {row['mean_a_low']:.3f} / {row['mean_a_high']:.3f}", flush=True)
    write_json(args.out / "resolution_normals.json",
               {"benchmark": "resolution_normals", "machine": machine(load0),
                "backend": backend_info(be), "factor": args.factor, "low": args.low,
                "upscaler": "bilinear", "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The same photo at two resolutions, default parameters: mean |ΔA| after resampling.

Each image (the built-in fur, and scikit-image's cat photo ``chelsea`` when installed) is
brought to a shorter side of LOW pixels (bicubic), and that image is enlarged FACTOR times
by two upscalers: bicubic (what image editors do by default: it adds overshoot, so the
enlarged relief is not the same surface) and bilinear (the enlarged height field is the
bilinear surface that the smaller image's SSAO taps already read, so the geometry is the
same). Both are rendered with the default SSAOParams (radius and height scale relative to
the texture) for every estimator, plus horizon S = 16, M = 32 (close to converged: what is
left there is not sampling noise). The difference is measured three ways:

- ``box``: the larger AO box-averaged to the smaller size, against the smaller AO;
- ``centres``: the larger AO at the smaller image's pixel centres (the 2×2 pixels around
  each), against the smaller AO: the same surface points;
- ``tile``: both AOs box-averaged to a quarter of the smaller size (the 4×4 jitter tile of
  the smaller image), which leaves out one-pixel structure and per-pixel sampling noise.

Each row also gives the floor of the first two measures: the smaller image against itself
rendered with ``seed=1`` (``mean_abs_diff_seed``: per-pixel sampling noise, which no
resolution can remove) and the same at the tile size (``mean_abs_diff_seed_tile``).

Writes JSON to --out.

    PYTHONPATH=src python benchmarks/horizon_resolution.py --out DIR
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from PIL import Image

import furao
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json
from furao.samples import fur

UPSCALERS = {"bicubic": Image.Resampling.BICUBIC, "bilinear": Image.Resampling.BILINEAR}


def photos(low: int) -> dict[str, np.ndarray]:
    found = {"built-in fur (512², seed 0)": resized(fur(512, 0).image, low)}
    try:
        from skimage import data

        found["scikit-image chelsea (cat, 451×300)"] = resized(data.chelsea(), low)
    except ImportError:
        pass
    return found


def resized(image: np.ndarray, short: int) -> np.ndarray:
    h, w = image.shape[:2]
    if min(h, w) == short:
        return image
    k = short / min(h, w)
    size = (round(w * k), round(h * k))
    return np.asarray(Image.fromarray(image).resize(size, Image.Resampling.BICUBIC))


def enlarged(image: np.ndarray, factor: int, upscaler: str) -> np.ndarray:
    h, w = image.shape[:2]
    return np.asarray(Image.fromarray(image).resize((w * factor, h * factor),
                                                    UPSCALERS[upscaler]))


def box_down(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return np.asarray(Image.fromarray(a.astype(np.float32)).resize(
        shape[::-1], Image.Resampling.BOX)).astype(np.float64)


def at_centres(a_high: np.ndarray, factor: int) -> np.ndarray:
    """The larger AO at the smaller image's pixel centres: the mean of the 2×2 pixels around
    each (a centre lies on their shared corner for an even factor)."""
    c = factor // 2
    return 0.25 * (a_high[c - 1::factor, c - 1::factor] + a_high[c::factor, c - 1::factor]
                   + a_high[c - 1::factor, c::factor] + a_high[c::factor, c::factor])


def estimators() -> dict[str, furao.SSAOParams]:
    return {"horizon (default)": furao.SSAOParams(),
            "horizon S=16 M=32": furao.SSAOParams(slices=16, steps=32),
            "hemisphere": furao.SSAOParams(method="hemisphere"),
            "sao": furao.SSAOParams(method="sao")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", type=int, default=512)
    ap.add_argument("--factor", type=int, default=8, help="enlargement (even)")
    ap.add_argument("--backend", default="opencl:pocl")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    load0 = load_average()
    be = furao.backends.get(args.backend)

    def ao(image: np.ndarray, params: furao.SSAOParams) -> np.ndarray:
        hm = furao.HeightMap.from_array(image)
        return furao.render(hm, params, outputs=("ao",), backend=be).ao.astype(np.float64)

    rows = []
    for name, low in photos(args.low).items():
        for upscaler in UPSCALERS:
            high = enlarged(low, args.factor, upscaler)
            for label, params in estimators().items():
                t0 = time.perf_counter()
                a_low, a_high = ao(low, params), ao(high, params)
                a_seed = ao(low, dataclasses.replace(params, seed=params.seed + 1))
                tile = (a_low.shape[0] // 4, a_low.shape[1] // 4)
                diffs = {
                    "box": np.abs(box_down(a_high, a_low.shape) - a_low).mean(),
                    "centres": np.abs(at_centres(a_high, args.factor) - a_low).mean(),
                    "tile": np.abs(box_down(a_high, tile) - box_down(a_low, tile)).mean(),
                    "seed": np.abs(a_seed - a_low).mean(),
                    "seed_tile": np.abs(box_down(a_seed, tile) - box_down(a_low, tile)).mean(),
                }
                rows.append({"image": name, "upscaler": upscaler, "estimator": label,
                             "low": list(low.shape[:2]), "high": list(high.shape[:2]),
                             **{f"mean_abs_diff_{k}": float(v) for k, v in diffs.items()},
                             "mean_a_low": float(a_low.mean()),
                             "mean_a_high": float(a_high.mean()),
                             "seconds": time.perf_counter() - t0})
                print(f"{name[:24]:24s} {upscaler:8s} {label:18s} "
                      + "  ".join(f"{k} {v:.4f}" for k, v in diffs.items())
                      + f"  mean A {a_low.mean():.3f} / {a_high.mean():.3f}", flush=True)
    write_json(args.out / "horizon_resolution.json",
               {"benchmark": "horizon_resolution", "machine": machine(load0),
                "backend": backend_info(be), "defaults": str(furao.SSAOParams()),
                "factor": args.factor, "rows": rows})
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

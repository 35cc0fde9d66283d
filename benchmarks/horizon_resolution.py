"""The same photo at two resolutions, default parameters: mean |ΔA| after resampling.

Each image (the built-in fur, and scikit-image's cat photo ``chelsea`` when installed) is
resized (bicubic) so that its shorter side is LOW and HIGH pixels; both are rendered with the
default SSAOParams (radius and height scale relative to the texture) for every estimator,
and the high-resolution AO is box-averaged down to the low one. Writes JSON to --out.

    PYTHONPATH=src python benchmarks/horizon_resolution.py --low 512 --high 4096 --out DIR
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from PIL import Image

import furao
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json
from furao.samples import fur


def photos() -> dict[str, np.ndarray]:
    found = {"built-in fur (512², seed 0)": fur(512, 0).image}
    try:
        from skimage import data

        found["scikit-image chelsea (cat, 451×300)"] = data.chelsea()
    except ImportError:
        pass
    return found


def resized(image: np.ndarray, short: int) -> np.ndarray:
    h, w = image.shape[:2]
    k = short / min(h, w)
    size = (round(w * k), round(h * k))
    return np.asarray(Image.fromarray(image).resize(size, Image.Resampling.BICUBIC))


def box_down(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return np.asarray(Image.fromarray(a.astype(np.float32)).resize(shape[::-1],
                                                                    Image.Resampling.BOX))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", type=int, default=512)
    ap.add_argument("--high", type=int, default=4096)
    ap.add_argument("--backend", default="warp:cpu")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    load0 = load_average()
    be = furao.backends.get(args.backend)
    rows = []
    for name, image in photos().items():
        low, high = resized(image, args.low), resized(image, args.high)
        for method in ("horizon", "hemisphere", "sao"):
            params = furao.SSAOParams(method=method)
            t0 = time.perf_counter()
            a_low = furao.render(furao.HeightMap.from_array(low), params, outputs=("ao",),
                                 backend=be).ao
            a_high = furao.render(furao.HeightMap.from_array(high), params, outputs=("ao",),
                                  backend=be).ao
            back = box_down(a_high, a_low.shape)
            diff = np.abs(back.astype(np.float64) - a_low)
            rows.append({"image": name, "method": method, "low": list(low.shape[:2]),
                         "high": list(high.shape[:2]), "mean_abs_diff": float(diff.mean()),
                         "mean_a_low": float(a_low.mean()), "mean_a_high": float(a_high.mean()),
                         "seconds": time.perf_counter() - t0})
            print(f"{name:40s} {method:10s} mean|ΔA| {diff.mean():.4f}  mean A "
                  f"{a_low.mean():.3f} / {a_high.mean():.3f}", flush=True)
    write_json(args.out / "horizon_resolution.json",
               {"benchmark": "horizon_resolution", "machine": machine(load0),
                "backend": backend_info(be), "defaults": str(furao.SSAOParams()),
                "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How good is the paper's assumption that L* is height? Measured on the built-in fur.

The procedural fur knows its true height. For each seed: Pearson and Spearman correlation of
L*/100 with the true height, and the AO error caused by using the L*-height instead of the
true height (the same estimator, N and samples on both, so only the height differs): for raw
L*/100 and for the min–max normalised L* (the ``normalize`` option). On the first seed, the
ray-marched reference AO of both heights is compared too (central crop).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import backends
from ..params import PAPER_PRESET
from ..reference import reference_ao
from .common import EDGE, device_scene, error_stats, fur_image, run_ao
from .meta import load_average, machine, registry
from .output import have_matplotlib, log, progress, save_figure, write_csv, write_json


@dataclass(frozen=True)
class HeightConfig:
    size: int = 512
    seeds: tuple[int, ...] = (0, 1, 2)
    crop: int = 128
    rays: int = 1024
    step: float = 0.5

    @classmethod
    def quick(cls) -> HeightConfig:
        return cls(size=64, seeds=(0,), crop=16, rays=256)


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n−1 with ties given their average rank."""
    flat = x.ravel()
    order = np.argsort(flat, kind="stable")
    ranks = np.empty(flat.size)
    ranks[order] = np.arange(flat.size)
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return sums[inverse] / counts[inverse]


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(np.ravel(a), np.ravel(b))[0, 1])


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    return pearson(_ranks(np.asarray(a)), _ranks(np.asarray(b)))


def _plot(lheight: np.ndarray, true: np.ndarray, ao_true: np.ndarray, ao_l: np.ndarray,
          path: Path, r: float) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 4), constrained_layout=True)
    axes[0].hexbin(true.ravel(), lheight.ravel(), gridsize=60, bins="log", cmap="viridis")
    axes[0].set_xlabel("true height")
    axes[0].set_ylabel("L*/100")
    axes[0].set_title(f"L*-height vs true height (Pearson r = {r:.3f})", fontsize=9)
    for ax, img, title in ((axes[1], ao_true, "AO on the true height"),
                           (axes[2], ao_l, "AO on the L*-height (normalised)")):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    diff = axes[3].imshow(ao_l - ao_true, cmap="RdBu", vmin=-0.5, vmax=0.5)
    axes[3].set_title("difference (L* − true)", fontsize=9)
    axes[3].axis("off")
    fig.colorbar(diff, ax=axes[3], fraction=0.046)
    return save_figure(path, fig)


def run_height(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
               show: bool = True) -> dict[str, Any]:
    """Run the height study (NumPy float64); write height.json, height.csv and height.png."""
    load0 = load_average()
    cfg = HeightConfig.quick() if quick else HeightConfig()
    be = backends.get("numpy", "float64")
    base = PAPER_PRESET
    rows: list[dict[str, Any]] = []
    reference: dict[str, Any] = {}
    figure = None
    log(f"height: built-in fur {cfg.size}², seeds {cfg.seeds}")
    for seed in progress(cfg.seeds, desc="height", enabled=show):
        image, true = fur_image(cfg.size, cfg.size, seed)
        true = np.asarray(true, dtype=np.float64)
        lstar = np.asarray(be.lstar(image), dtype=np.float64)
        lh = lstar / 100.0
        lo, hi = lh.min(), lh.max()
        heights = {"L*/100": lh, "L* normalised": (lh - lo) / (hi - lo) if hi > lo else lh}
        fit = np.polyfit(true.ravel(), lh.ravel(), 1)
        row: dict[str, Any] = {"seed": seed, "size": cfg.size,
                               "pearson": pearson(lh, true), "spearman": spearman(lh, true),
                               "fit_slope": float(fit[0]), "fit_intercept": float(fit[1]),
                               "lstar_height_min": float(lo), "lstar_height_max": float(hi)}
        truth_scene = device_scene(be, image, base, height=true)
        for method in ("hemisphere", "sao"):
            p = replace(base, method=method)
            ao_true = np.asarray(run_ao(truth_scene, p))
            for label, h in heights.items():
                ao = np.asarray(run_ao(device_scene(be, image, base, height=h), p))
                for k, v in error_stats(ao, ao_true).items():
                    row[f"{method} {label} {k}"] = v
                if seed == cfg.seeds[0] and method == "hemisphere" and label == "L* normalised":
                    figure = _plot(lh, true, ao_true, ao, out / "height.png", row["pearson"])
        rows.append(row)
        log(f"  seed {seed}: Pearson r = {row['pearson']:.4f}, Spearman ρ = "
            f"{row['spearman']:.4f}; hemisphere AO RMSE from L*/100 "
            f"{row['hemisphere L*/100 rmse']:.4f}, normalised "
            f"{row['hemisphere L* normalised rmse']:.4f}")
        if seed == cfg.seeds[0]:
            lo_c = (cfg.size - cfg.crop) // 2
            region = (lo_c, lo_c + cfg.crop, lo_c, lo_c + cfg.crop)
            kw = {"height_scale": base.height_scale, "radius": base.radius, "bias": base.bias,
                  "rays": cfg.rays, "step": cfg.step, "edge": EDGE, "region": region,
                  "seed": base.seed}
            ref_true = reference_ao(true, **kw)
            for label, h in heights.items():
                reference[label] = error_stats(reference_ao(h, **kw), ref_true)
            reference["region_y0_y1_x0_x1"] = list(region)
            reference["rays"] = cfg.rays
    result = {
        "benchmark": "height",
        "quick": quick,
        "config": {"size": cfg.size, "seeds": list(cfg.seeds), "edge": EDGE,
                   "ssao": base.__dict__, "backend": be.name + " float64",
                   "texture": "built-in fur (samples.fur), true height from the generator",
                   "reference_crop": cfg.crop, "reference_rays": cfg.rays},
        "machine": machine(load0),
        "registry": registry(),
        "summary": {
            "pearson_mean": float(np.mean([r["pearson"] for r in rows])),
            "spearman_mean": float(np.mean([r["spearman"] for r in rows])),
            **{f"{m} {lab} rmse_mean": float(np.mean([r[f"{m} {lab} rmse"] for r in rows]))
               for m in ("hemisphere", "sao") for lab in ("L*/100", "L* normalised")},
        },
        "reference_ao_error": reference,
        "rows": rows,
        "figures": [figure.name] if figure is not None else [],
    }
    write_json(out / "height.json", result)
    write_csv(out / "height.csv", rows)
    return result

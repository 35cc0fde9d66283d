"""How good is the paper's assumption that L* is height, and how good are the de-shading
and the direction estimate? Measured on the built-in fur, which knows its true height, albedo
and strand directions.

For each seed, two photos: the fur as generated, and the same fur under a known baked-in
illumination (:func:`furao.samples.lit_fur`: a gradient and a soft shadow).

* **Height → AO.** SSAO (both estimators, default parameters) on L*/100, on the de-shaded
  (Retinex) L*/100, on the best affine fit of L* to the true height (the most any linear
  use of L* can give) and on the true height itself (the estimator's own error), each scored
  against the ray-marched reference AO of the *true* height (bias 0, step 0.1 px, central
  crop); the baseline is the best constant AO (the reference's mean).
* **De-shading.** CIE ΔE 2000 (colour-science) between the recovered and the true albedo for
  ``deshade="blur"`` and ``"retinex"``, as is and scale-invariant (each at its best single
  gain: one photo cannot tell the exposure), plus the floor of dividing out the known
  illumination; and the height error (RMSE of the affine fit, Pearson r) of both.
* **Direction.** Median angular error of the estimate against the true top-strand angle where
  the confidence is >= 0.5 (goal <= 10°), and over every strand pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import backends, deshade, direction
from .. import colour as fcolour
from ..backends.base import Backend
from ..heightmap import HeightMap
from ..params import PAPER_PRESET, Method, SSAOParams
from ..pipeline import render
from ..reference import reference_ao
from ..samples import FurSample, LitFur, fur, lit_fur
from .common import EDGE, device_scene, error_stats, quiet_colour, run_ao
from .meta import load_average, machine, record, registry
from .output import have_matplotlib, log, progress, save_figure, write_csv, write_json

#: The heights whose AO is scored, per photo.
HEIGHTS = ("L*/100", "de-shaded L*/100", "affine fit of L*")
METHODS: tuple[Method, ...] = ("hemisphere", "sao")


@dataclass(frozen=True)
class HeightConfig:
    size: int = 512
    seeds: tuple[int, ...] = (0, 1, 2)
    crop: int = 64
    rays: int = 256
    step: float = 0.1

    @classmethod
    def quick(cls) -> HeightConfig:
        return cls(size=64, seeds=(0,), crop=16, rays=64)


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


def affine_fit(x: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The least-squares a·x + b closest to ``target``."""
    a, b = np.polyfit(np.ravel(x), np.ravel(target), 1)
    return a * x + b


def delta_e(recovered: np.ndarray, true_lab: np.ndarray) -> np.ndarray:
    """Per-pixel CIE ΔE 2000 of a linear RGB albedo against a true CIE Lab one."""
    cs = quiet_colour()
    lab = fcolour.rgb_linear_to_lab(np.maximum(np.asarray(recovered, np.float64), 0.0))
    return np.asarray(cs.delta_E(lab, true_lab, method="CIE 2000"))


def scale_invariant_delta_e(recovered: np.ndarray, true_lab: np.ndarray) -> tuple[float, float]:
    """(mean ΔE 2000 at the best single gain, that gain): golden-section search on log gain."""
    lo, hi = -3.0, 3.0
    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0

    def cost(log_gain: float) -> float:
        return float(np.mean(delta_e(recovered * math.exp(log_gain), true_lab)))

    a, b = hi - inv_phi * (hi - lo), lo + inv_phi * (hi - lo)
    fa, fb = cost(a), cost(b)
    while hi - lo > 2e-3:
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - inv_phi * (hi - lo)
            fa = cost(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + inv_phi * (hi - lo)
            fb = cost(b)
    best = (lo + hi) / 2.0
    return cost(best), math.exp(best)


def albedo_scores(lit: LitFur, be: Backend) -> dict[str, Any]:
    """ΔE of blur, Retinex and the known-illumination floor; height error of blur/Retinex."""
    true_lab = fcolour.rgb_linear_to_lab(lit.fur.albedo.astype(np.float64))
    true_h = lit.fur.height.astype(np.float64)
    hm = HeightMap.from_array(lit.image, edge=EDGE)
    photo = fcolour.srgb_decode(lit.image.astype(np.float64) / 255.0)
    albedos = {m: render(hm.with_options(deshade=m, deshade_height=True),
                         outputs=("albedo", "height"), backend=be) for m in deshade.DESHADES}
    recovered = {m: np.asarray(r.albedo, np.float64) for m, r in albedos.items()}
    recovered["known illumination divided out"] = photo / lit.illumination[..., None]
    out: dict[str, Any] = {}
    for label, rec in recovered.items():
        de = delta_e(rec, true_lab)
        si, gain = scale_invariant_delta_e(rec, true_lab)
        out[label] = {"delta_e_mean": float(de.mean()), "delta_e_median": float(np.median(de)),
                      "delta_e_scale_invariant": si, "best_gain": gain}
    for m, r in albedos.items():
        h = np.asarray(r.height, np.float64)
        out[m].update({"height_pearson": pearson(h, true_h),
                       "height_affine_rmse": float(np.sqrt(np.mean(
                           (affine_fit(h, true_h) - true_h) ** 2)))})
    out["retinex / blur (scale-invariant ΔE)"] = (out["retinex"]["delta_e_scale_invariant"]
                                                  / out["blur"]["delta_e_scale_invariant"])
    return out


def direction_scores(sample: FurSample) -> dict[str, float]:
    """Median angular error (degrees) of the default estimate against the true strands."""
    field = direction.estimate(sample.image, edge=EDGE)
    strands = np.isfinite(sample.direction)
    err = np.degrees(direction.angular_error(field[..., 0], sample.direction))
    confident = strands & (field[..., 1] >= 0.5)
    return {"median_deg_confident": float(np.median(err[confident])) if confident.any()
            else float("nan"),
            "confident_fraction": float(confident.sum() / max(strands.sum(), 1)),
            "median_deg_all": float(np.median(err[strands])),
            "p90_deg_confident": float(np.percentile(err[confident], 90)) if confident.any()
            else float("nan")}


def _crop(a: Any, region: tuple[int, int, int, int]) -> np.ndarray:
    y0, y1, x0, x1 = region
    return np.asarray(a, dtype=np.float64)[y0:y1, x0:x1]


def ao_scores(photos: dict[str, np.ndarray], true: np.ndarray, be: Backend, base: SSAOParams,
              cfg: HeightConfig) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Every height's SSAO against the reference AO of the true height (central crop)."""
    lo = (cfg.size - cfg.crop) // 2
    region = (lo, lo + cfg.crop, lo, lo + cfg.crop)
    ref = reference_ao(true, height_scale=float(base.height_scale), radius=float(base.radius),
                       bias=0.0,
                       rays=cfg.rays, step=cfg.step, edge=EDGE, region=region, seed=base.seed)
    heights: dict[str, np.ndarray] = {"true height": true}
    for photo, image in photos.items():
        prefix = "" if photo == "fur" else f"{photo} "
        lh = np.asarray(be.lstar(image), np.float64) / 100.0
        hm = HeightMap.from_array(image, edge=EDGE)
        deshaded = np.asarray(render(hm.with_options(deshade="retinex", deshade_height=True),
                                     outputs="height",
                                     backend=be).height, np.float64)
        heights.update({f"{prefix}L*/100": lh, f"{prefix}de-shaded L*/100": deshaded,
                        f"{prefix}affine fit of L*": affine_fit(lh, true)})
    scores: dict[str, Any] = {"constant AO": error_stats(np.full_like(ref, ref.mean()), ref)}
    maps: dict[str, np.ndarray] = {"reference AO (true height)": ref}
    for method in METHODS:
        p = replace(base, method=method)
        full = {label: np.asarray(run_ao(device_scene(be, photos["fur"], base, height=h), p),
                                  dtype=np.float64) for label, h in heights.items()}
        same = full["true height"]
        scores[f"{method} constant AO vs SSAO of the true height"] = error_stats(
            np.full_like(same, same.mean()), same)
        for label, ao in full.items():
            scores[f"{method} {label}"] = error_stats(_crop(ao, region), ref)
            if label != "true height":
                scores[f"{method} {label} vs SSAO of the true height"] = error_stats(ao, same)
            if method == "hemisphere":
                maps[label] = _crop(ao, region)
    scores["region_y0_y1_x0_x1"] = list(region)
    return scores, maps


def _plot(maps: dict[str, np.ndarray], path: Path) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    names = ["reference AO (true height)", "true height", "lit fur L*/100",
             "lit fur de-shaded L*/100", "lit fur affine fit of L*"]
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4),
                             constrained_layout=True)
    for ax, name in zip(axes, names, strict=True):
        ax.imshow(maps[name], cmap="gray", vmin=0, vmax=1)
        ax.set_title(name if name.startswith("reference") else f"hemisphere SSAO\n{name}",
                     fontsize=8)
        ax.axis("off")
    return save_figure(path, fig)


def _summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    keys = [k for k, v in rows[0].items() if isinstance(v, float)]
    return {f"{k} mean": float(np.mean([r[k] for r in rows])) for k in keys}


def _row(seed: int, ao: dict[str, Any], alb: dict[str, Any], dirs: dict[str, float],
         lh: np.ndarray, true: np.ndarray) -> dict[str, Any]:
    row: dict[str, Any] = {"seed": seed, "pearson": pearson(lh, true),
                           "spearman": spearman(lh, true)}
    for label, stats in ao.items():
        if isinstance(stats, dict):
            row[f"{label} rmse"] = stats["rmse"]
    for label, stats in alb.items():
        if isinstance(stats, dict):
            for k, v in stats.items():
                row[f"albedo {label} {k}"] = v
    row["albedo retinex / blur"] = alb["retinex / blur (scale-invariant ΔE)"]
    row.update({f"direction {k}": v for k, v in dirs.items()})
    return row


#: The AO rows of the summary table: (label, row key stem).
_AO_ROWS = (("constant AO (reference mean)", "constant AO"),
            ("true height (the estimator's own error)", "{m} true height"),
            ("L*/100", "{m} L*/100"), ("de-shaded L*/100", "{m} de-shaded L*/100"),
            ("affine fit of L* to the true height", "{m} affine fit of L*"),
            ("lit fur: L*/100", "{m} lit fur L*/100"),
            ("lit fur: de-shaded L*/100", "{m} lit fur de-shaded L*/100"),
            ("lit fur: affine fit of L*", "{m} lit fur affine fit of L*"))


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    return float(np.mean([r[key] for r in rows]))


def summary_md(result: dict[str, Any]) -> str:
    """The study as Markdown tables (means over seeds; docs/benchmarks.md's section)."""
    rows = result["rows"]
    ref = result["config"]["reference"]
    lines = [f"Built-in fur {result['config']['size']}², seeds {result['config']['seeds']}; "
             f"Pearson r of L* with the true height {_mean(rows, 'pearson'):.3f}, Spearman ρ "
             f"{_mean(rows, 'spearman'):.3f}. AO RMSE against the reference AO of the true "
             f"height (M = {ref['rays']}, step {ref['step']} px, bias 0, central "
             f"{ref['crop']}² crop):", "",
             "| height used | hemisphere | sao |", "|---|---|---|"]
    for label, key in _AO_ROWS:
        cells = [f"{_mean(rows, key.format(m=m) + ' rmse'):.4f}" for m in METHODS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "The same heights against the *same estimator* on the true height (whole "
              "image; only the height differs, so this isolates the error L* as height "
              "causes):", "", "| height used | hemisphere | sao |", "|---|---|---|"]
    for label, key in _AO_ROWS:
        if "true height" in key:
            continue
        stem = key.replace("constant AO", "{m} constant AO")
        cells = [f"{_mean(rows, stem.format(m=m) + ' vs SSAO of the true height rmse'):.4f}"
                 for m in METHODS]
        lines.append(f"| {label.replace(' (reference mean)', '')} | " + " | ".join(cells)
                     + " |")
    lines += ["", "De-shading of the lit fur (CIE ΔE 2000 to the true albedo; height: the "
              "affine-fit RMSE and Pearson r against the true height):", "",
              "| method | ΔE mean | ΔE median | ΔE scale-invariant | height RMSE | height r |",
              "|---|---|---|---|---|---|"]
    for m in (*deshade.DESHADES, "known illumination divided out"):
        k = f"albedo {m} "
        height = ([f"{_mean(rows, k + 'height_affine_rmse'):.4f}",
                   f"{_mean(rows, k + 'height_pearson'):.3f}"] if m in deshade.DESHADES
                  else ["–", "–"])
        lines.append(f"| {m} | {_mean(rows, k + 'delta_e_mean'):.2f} | "
                     f"{_mean(rows, k + 'delta_e_median'):.2f} | "
                     f"{_mean(rows, k + 'delta_e_scale_invariant'):.2f} | "
                     + " | ".join(height) + " |")
    lines += ["", f"Direction (default options): median error "
              f"{_mean(rows, 'direction median_deg_confident'):.1f}° where the confidence is "
              f">= 0.5 ({100 * _mean(rows, 'direction confident_fraction'):.0f} % of strand "
              f"pixels), {_mean(rows, 'direction median_deg_all'):.1f}° over all strand pixels."]
    return "\n".join(lines)


def run_height(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
               show: bool = True) -> dict[str, Any]:
    """Run the study (NumPy float64); write height.json, height.csv and height.png."""
    load0 = load_average()
    cfg = HeightConfig.quick() if quick else HeightConfig()
    be = backends.get("numpy", "float64")
    base = PAPER_PRESET
    rows: list[dict[str, Any]] = []
    details: dict[str, Any] = {}
    figure = None
    log(f"height: built-in fur {cfg.size}², seeds {cfg.seeds}")
    for seed in progress(cfg.seeds, desc="height", enabled=show):
        sample = fur(cfg.size, seed)
        lit = lit_fur(cfg.size, seed)
        true = sample.height.astype(np.float64)
        photos = {"fur": sample.image, "lit fur": lit.image}
        ao, maps = ao_scores(photos, true, be, base, cfg)
        alb = albedo_scores(lit, be)
        dirs = direction_scores(sample)
        lh = np.asarray(be.lstar(sample.image), np.float64) / 100.0
        rows.append(_row(seed, ao, alb, dirs, lh, true))
        details[f"seed {seed}"] = {"ao": ao, "albedo": alb, "direction": dirs}
        if seed == cfg.seeds[0]:
            figure = _plot(maps, out / "height.png")
        r = rows[-1]
        log(f"  seed {seed}: AO RMSE (hemisphere) constant "
            f"{r['constant AO rmse']:.4f}, L* {r['hemisphere L*/100 rmse']:.4f}, "
            f"true {r['hemisphere true height rmse']:.4f}; ΔE (scale-inv.) blur "
            f"{r['albedo blur delta_e_scale_invariant']:.2f}, retinex "
            f"{r['albedo retinex delta_e_scale_invariant']:.2f}; direction "
            f"{r['direction median_deg_confident']:.1f}°")
    result = {
        "benchmark": "height",
        "quick": quick,
        "config": {"size": cfg.size, "seeds": list(cfg.seeds), "edge": EDGE,
                   "ssao": record(base), "backend": be.name + " float64",
                   "texture": "built-in fur (samples.fur / samples.lit_fur): true height, "
                              "albedo and strand directions from the generator",
                   "reference": {"crop": cfg.crop, "rays": cfg.rays, "step": cfg.step,
                                 "bias": 0.0},
                   "direction": direction.DirectionOptions().__dict__,
                   "illumination_sigma":
                       HeightMap.__dataclass_fields__["illumination_sigma"].default},
        "machine": machine(load0),
        "registry": registry(),
        "summary": _summary(rows),
        "details": details,
        "rows": rows,
        "figures": [figure.name] if figure is not None else [],
    }
    write_json(out / "height.json", result)
    write_csv(out / "height.csv", rows)
    return result

"""Error against run time: both estimators, N = 4 … 256, each backend, two references.

(a) the same estimator converged: N = 4096 on the NumPy backend in float64 (same preset
otherwise, same denoise), scored on the whole texture; (b) the ray-marched reference AO of
:mod:`furao.reference` (M rays per pixel), scored on a central crop. Each preset is run with
and without the default 4×4 denoise. The SSAO input is the paper's: height = L*/100 of the
built-in fur; the reference marches the same height field.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import backends
from ..params import Method, SSAOParams
from ..reference import reference_ao
from .common import (
    EDGE,
    SAMPLE_COUNTS,
    device_scene,
    error_stats,
    fur_image,
    preset_label,
    run_ao,
    select_backends,
)
from .meta import backend_info, load_average, machine, registry
from .output import have_matplotlib, log, progress, save_figure, write_csv, write_json
from .timing import measure

METHODS: tuple[Method, ...] = ("hemisphere", "sao")


@dataclass(frozen=True)
class ErrorConfig:
    """Sizes of one error run."""

    size: int = 256
    """Side of the (tileable) fur texture, pixels."""
    crop: int = 128
    """Side of the central crop scored against the ray-marched reference."""
    rays: int = 1024
    step: float = 0.5
    converged: int = 4096
    samples: tuple[int, ...] = SAMPLE_COUNTS
    blurs: tuple[int, ...] = (0, 4)
    repeats: int = 20
    warmup: int = 2
    budget_s: float = 5.0

    @classmethod
    def quick(cls) -> ErrorConfig:
        return cls(size=64, crop=24, rays=256, converged=512, samples=(4, 16, 64), repeats=3,
                   warmup=1, budget_s=1.0)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (time, error) that no other point beats on both (≤, one <)."""
    front = []
    for i, (t, e) in enumerate(points):
        dominated = any((t2 <= t and e2 <= e) and (t2 < t or e2 < e)
                        for j, (t2, e2) in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return front


def _plot(rows: list[dict[str, Any]], key: str, title: str, path: Path) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["backend"] for r in rows))
    fig, axes = plt.subplots(1, len(names), figsize=(5.6 * len(names), 4.6), squeeze=False,
                             constrained_layout=True)
    styles = {("hemisphere", 0): ("tab:blue", "o", "--"), ("hemisphere", 4): ("tab:blue", "s", "-"),
              ("sao", 0): ("tab:orange", "o", "--"), ("sao", 4): ("tab:orange", "s", "-")}
    for ax, name in zip(axes[0], names, strict=True):
        mine = [r for r in rows if r["backend"] == name]
        for (method, blur), (colour, marker, line) in styles.items():
            pts = sorted((r["time_ms"], r[f"{key}_rmse"], r["samples"]) for r in mine
                         if r["method"] == method and r["blur"] == blur)
            if not pts:
                continue
            xs, ys, ns = zip(*pts, strict=True)
            ax.plot(xs, ys, line, color=colour, marker=marker, ms=4,
                    label=f"{method}, blur {blur}")
            for x, y, n in pts:
                ax.annotate(str(n), (x, y), textcoords="offset points", xytext=(3, 3),
                            fontsize=6, color=colour)
        front = sorted((r["time_ms"], r[f"{key}_rmse"]) for r in mine if r[f"{key}_pareto"])
        if front:
            fx, fy = zip(*front, strict=True)
            ax.step(fx, fy, where="post", color="k", lw=0.8, alpha=0.6)
            ax.scatter(fx, fy, s=60, facecolors="none", edgecolors="k", label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"SSAO time, ms ({mine[0]['pixels']} px)")
        ax.set_ylabel("RMSE of A")
        ax.set_title(name, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_figure(path, fig)


def _plot_maps(maps: list[tuple[str, np.ndarray]], path: Path) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(maps), figsize=(3.2 * len(maps), 3.4))
    for ax, (title, img) in zip(axes, maps, strict=True):
        ax.imshow(img, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_title(f"{title}\nmean {float(np.mean(img)):.3f}", fontsize=8)
        ax.axis("off")
    return save_figure(path, fig)


def run_error(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
              show: bool = True) -> dict[str, Any]:
    """Run the sweep; write error.json, error.csv and one Pareto PNG per reference."""
    load0 = load_average()
    cfg = ErrorConfig.quick() if quick else ErrorConfig()
    chosen = select_backends(backend_names)
    image, _ = fur_image(cfg.size, cfg.size)
    lo = (cfg.size - cfg.crop) // 2
    region = (lo, lo + cfg.crop, lo, lo + cfg.crop)
    crop = (slice(lo, lo + cfg.crop), slice(lo, lo + cfg.crop))
    base = SSAOParams()
    log(f"error: {cfg.size}² fur, N in {cfg.samples}, backends "
        + ", ".join(b.name for b in chosen))

    # (b) the ray-marched reference on the L*-height, central crop
    ref64 = backends.get("numpy", "float64")
    scene64 = device_scene(ref64, image, base)
    height = np.asarray(scene64.height, dtype=np.float64)
    pixels = cfg.crop * cfg.crop
    bar = None
    if show:
        try:
            from tqdm import tqdm

            bar = tqdm(total=pixels, desc=f"reference AO, M = {cfg.rays}", leave=False,
                       unit="px")
        except ImportError:
            bar = None
    a_ref = reference_ao(height, height_scale=base.height_scale, radius=base.radius,
                         bias=base.bias, rays=cfg.rays, step=cfg.step, edge=EDGE, region=region,
                         seed=base.seed, progress=bar.update if bar is not None else None)
    if bar is not None:
        bar.close()

    # (a) each estimator converged (float64 NumPy), with and without the denoise
    converged: dict[tuple[str, int], np.ndarray] = {}
    for method in progress(METHODS, desc=f"converged N = {cfg.converged}", enabled=show):
        p = replace(base, method=method, samples=cfg.converged, blur=0)
        raw = run_ao(scene64, p, denoise=False)
        for blur in cfg.blurs:
            converged[(method, blur)] = raw if blur < 2 else \
                ref64.impl.denoise(raw, None, blur)
    conv_vs_ref = {f"{m}, blur {b}": error_stats(a[crop], a_ref)
                   for (m, b), a in converged.items()}

    rows: list[dict[str, Any]] = []
    for backend in chosen:
        scene = device_scene(backend, image, base)
        impl = backend.impl
        presets = [(m, n, b) for m in METHODS for n in cfg.samples for b in cfg.blurs]
        for method, n, blur in progress(presets, desc=f"error {backend.name}", enabled=show):
            p = replace(base, method=method, samples=n, blur=blur)
            t = measure(lambda p=p, scene=scene: run_ao(scene, p),  # type: ignore[misc]
                        impl=impl, repeats=cfg.repeats,
                        warmup=cfg.warmup, budget_s=cfg.budget_s, min_repeats=3)
            ao = np.asarray(impl.to_numpy(run_ao(scene, p)), dtype=np.float64)
            a = error_stats(ao, converged[(method, blur)])
            b = error_stats(ao[crop], a_ref)
            rows.append({
                "backend": backend.name, "device": backend.device, "method": method,
                "samples": n, "blur": blur, "preset": preset_label(method, n)
                + (f", blur {blur}" if blur else ", no denoise"),
                "pixels": cfg.size * cfg.size, "time_ms": t.median_ms,
                "ms_per_mp": t.median_ms / (cfg.size * cfg.size / 1e6),
                "repeats": t.repeats, "clock": t.clock,
                **{f"converged_{k}": v for k, v in a.items()},
                **{f"reference_{k}": v for k, v in b.items()},
            })
    summary: dict[str, Any] = {}
    for key in ("converged", "reference"):
        summary[key] = {}
        for name in dict.fromkeys(r["backend"] for r in rows):
            mine = [r for r in rows if r["backend"] == name]
            front = pareto_front([(r["time_ms"], r[f"{key}_rmse"]) for r in mine])
            for i, r in enumerate(mine):
                r[f"{key}_pareto"] = i in front
            entry: dict[str, Any] = {
                "all": [mine[i]["preset"] for i in sorted(front, key=lambda i: mine[i]["time_ms"])]
            }
            for method in METHODS:
                idx = [i for i, r in enumerate(mine) if r["method"] == method]
                sub = pareto_front([(mine[i]["time_ms"], mine[i][f"{key}_rmse"]) for i in idx])
                entry[method] = [mine[idx[j]]["preset"]
                                 for j in sorted(sub, key=lambda j: mine[idx[j]]["time_ms"])]
            default = [r for r in mine if r["method"] == base.method
                       and r["samples"] == base.samples and r["blur"] == base.blur]
            if default:
                entry["default_preset"] = default[0]["preset"]
                entry["default_on_front"] = bool(default[0][f"{key}_pareto"])
            summary[key][name] = entry
    figures = []
    default_rows = {}
    for method in METHODS:
        p = replace(base, method=method)
        default_rows[method] = np.asarray(run_ao(scene64, p))[crop]
    maps = [("height = L*/100", height[crop]),
            (f"ray-marched, M = {cfg.rays}", a_ref),
            (f"hemisphere converged (N = {cfg.converged}, blur {base.blur})",
             converged[("hemisphere", base.blur)][crop] if ("hemisphere", base.blur) in
             converged else converged[("hemisphere", 0)][crop]),
            (f"hemisphere N = {base.samples}, blur {base.blur}", default_rows["hemisphere"]),
            (f"sao N = {base.samples}, blur {base.blur}", default_rows["sao"])]
    path = _plot_maps(maps, out / "error_maps.png")
    if path is not None:
        figures.append(path.name)
    for key, title in (("converged", f"RMSE vs the same estimator converged "
                        f"(N = {cfg.converged}, float64), {cfg.size}² fur"),
                       ("reference", f"RMSE vs the ray-marched reference AO "
                        f"(M = {cfg.rays}), central {cfg.crop}² crop")):
        path = _plot(rows, key, title, out / f"error_pareto_{key}.png")
        if path is not None:
            figures.append(path.name)
    result = {
        "benchmark": "error",
        "quick": quick,
        "config": {**{k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in cfg.__dict__.items()},
                   "texture": f"built-in fur {cfg.size}×{cfg.size} (seed 0), height = L*/100",
                   "edge": EDGE, "crop_region_y0_y1_x0_x1": list(region),
                   "base_params": base.__dict__,
                   "reference": f"ray-marched AO, M = {cfg.rays} cosine-weighted rays, step "
                                f"{cfg.step} px, R = {base.radius:g}, bias {base.bias:g} "
                                f"along N, on the central {cfg.crop}×{cfg.crop} crop",
                   "converged": f"same estimator, N = {cfg.converged}, NumPy float64, whole "
                                f"texture; blur-4 presets compare with the blurred converged"},
        "machine": machine(load0),
        "backends": [backend_info(b) for b in chosen],
        "registry": registry(),
        "converged_vs_reference": conv_vs_ref,
        "reference_ao_mean": float(np.mean(a_ref)),
        "pareto_front": summary,
        "rows": rows,
        "figures": figures,
    }
    write_json(out / "error.json", result)
    write_csv(out / "error.csv", rows)
    for key in ("converged", "reference"):
        for name, entry in summary[key].items():
            log(f"  Pareto front vs {key} on {name}: " + "; ".join(entry["all"]))
    return result

"""Error against run time: the three estimators on each backend, against the ray-traced AO.

The scene is the built-in fur (256², height = L*/100, height scale 24 px, wrap edges). The
reference is :func:`furao.reference.reference_ao` (M = 1024 rays, steps of 0.1 px, an exact
test at R) on a central 64² crop, at each radius R ∈ {6, 12, 24} px. Each preset — horizon
S ∈ {1, 2, 4, 8, 16} × M ∈ {2, 4, 8, 16, 32}, hemisphere and sao N ∈ {4 … 256}, each raw
and with the 4×4 box denoise — runs with 8 kernel seeds; its error against the reference is
reported as the mean ± standard deviation over the seeds (RMSE, mean signed error, p99 of
|ΔA|, Pearson correlation). Only the crop is shaded: SSAO runs on the crop plus an apron
wider than any tap reaches (masked), so a run costs what those pixels cost, and times are
given per megapixel of shaded pixels. A preset is on the front only where no other preset
is as fast and better by more than both spreads (mean + std < mean − std).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .. import backends
from ..params import Camera, SSAOParams
from ..reference import reference_ao
from ..sampling import samples_for
from .common import EDGE, SAMPLE_COUNTS, device_scene, error_stats, fur_image, select_backends
from .meta import backend_info, load_average, machine, registry
from .output import have_matplotlib, log, progress, save_figure, write_csv, write_json
from .timing import measure

METHODS = ("horizon", "hemisphere", "sao")
#: The horizon grid: slices S × steps per side M.
HORIZON_SLICES = (1, 2, 4, 8, 16)
HORIZON_STEPS = (2, 4, 8, 16, 32)
#: Pixels around the crop that the shaded window keeps (more than any tap reaches at R = 24).
APRON = 32
STATS = ("rmse", "mean", "p99_abs", "corr")


@dataclass(frozen=True)
class ErrorConfig:
    """Sizes of one error run."""

    size: int = 256
    """Side of the (tileable) fur texture, pixels."""
    crop: int = 64
    """Side of the central crop that is shaded and scored."""
    radii: tuple[float, ...] = (6.0, 12.0, 24.0)
    height_scale: float = 24.0
    rays: int = 1024
    step: float = 0.1
    seeds: int = 8
    samples: tuple[int, ...] = SAMPLE_COUNTS
    slices: tuple[int, ...] = HORIZON_SLICES
    steps: tuple[int, ...] = HORIZON_STEPS
    blurs: tuple[int, ...] = (0, 4)
    converged: tuple[int, int] = (32, 64)
    """Horizon (S, M) of the convergence check on NumPy float64."""
    repeats: int = 5
    warmup: int = 1
    budget_s: float = 2.0

    @classmethod
    def quick(cls) -> ErrorConfig:
        return cls(size=64, crop=16, radii=(6.0,), rays=256, seeds=2, samples=(4, 16),
                   slices=(1, 4), steps=(2, 8), converged=(8, 16), repeats=2)


def presets(cfg: ErrorConfig, radius: float) -> list[SSAOParams]:
    """Every raw preset of the sweep at ``radius`` (seed 0, no denoise)."""
    base = SSAOParams(radius=radius, height_scale=cfg.height_scale, blur=0, seed=0)
    out = [replace(base, method="horizon", slices=s, steps=m)
           for s in cfg.slices for m in cfg.steps]
    out += [replace(base, method=method, samples=n) for method in ("hemisphere", "sao")
            for n in cfg.samples]
    return out


def label(p: SSAOParams, blur: int) -> str:
    size = f"S={p.slices} M={p.steps}" if p.method == "horizon" else f"N={p.samples}"
    return f"{p.method} {size}" + (f", blur {blur}" if blur >= 2 else "")


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (time, error) that no other point beats on both (≤, one <)."""
    return [i for i, (t, e) in enumerate(points)
            if not any(t2 <= t and e2 <= e and (t2 < t or e2 < e)
                       for j, (t2, e2) in enumerate(points) if j != i)]


def significant_front(points: list[tuple[float, float, float]]) -> list[int]:
    """Indices of the points (time, error mean, error spread) that no other point beats: j
    beats i where t_j <= t_i and mean_j + spread_j < mean_i − spread_i."""
    front = []
    for i, (t, e, s) in enumerate(points):
        if not any(t2 <= t and e2 + s2 < e - s
                   for j, (t2, e2, s2) in enumerate(points) if j != i):
            front.append(i)
    return front


@dataclass
class _Window:
    """The shaded window of one backend: crop plus apron, as device arrays."""

    depth: Any
    normals: Any
    mask: Any
    crop: tuple[slice, slice]


def _window(backend: Any, image: np.ndarray, cfg: ErrorConfig) -> _Window:
    """The backend's own texture surface, cut to the crop plus apron; the apron is masked."""
    impl = backend.impl
    scene = device_scene(backend, image, SSAOParams(height_scale=cfg.height_scale))
    lo = (cfg.size - cfg.crop) // 2
    a = min(APRON, lo)
    win = (slice(lo - a, lo + cfg.crop + a), slice(lo - a, lo + cfg.crop + a))
    depth = np.ascontiguousarray(impl.to_numpy(scene.depth)[win])
    normals = np.ascontiguousarray(impl.to_numpy(scene.normals)[win])
    mask = np.ones(depth.shape, dtype=np.uint8)
    crop = (slice(a, a + cfg.crop), slice(a, a + cfg.crop))
    mask[crop] = 0
    return _Window(impl.to_device(depth), impl.to_device(normals), impl.to_device(mask), crop)


def _summary(per_seed: list[dict[str, float]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in STATS:
        values = np.array([s[key] for s in per_seed], dtype=np.float64)
        out[f"{key}_mean"] = float(np.mean(values))
        out[f"{key}_std"] = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
        out[f"{key}_min"] = float(np.min(values))
        out[f"{key}_max"] = float(np.max(values))
    out["rmse_seeds"] = [s["rmse"] for s in per_seed]
    return out


def _sweep_backend(backend: Any, image: np.ndarray, refs: dict[float, np.ndarray],
                   cfg: ErrorConfig, show: bool) -> list[dict[str, Any]]:
    """Every preset × seed × radius on one backend: rows with timing and error summaries."""
    impl = backend.impl
    win = _window(backend, image, cfg)
    cam = Camera.orthographic()
    pixels = cfg.crop * cfg.crop

    def ssao(p: SSAOParams) -> Any:
        return impl.ssao(win.depth, win.normals, win.mask, cam, p, samples_for(p), "clamp")

    first = ssao(presets(cfg, cfg.radii[0])[0])
    denoise_t = measure(lambda: impl.denoise(first, win.mask, 4), impl=impl,
                        repeats=cfg.repeats, warmup=cfg.warmup, budget_s=cfg.budget_s)
    jobs = [(r, p) for r in cfg.radii for p in presets(cfg, r)]
    rows: list[dict[str, Any]] = []
    for radius, p in progress(jobs, desc=f"error {backend.name}", enabled=show):
        t = measure(partial(ssao, p), impl=impl, repeats=cfg.repeats, warmup=cfg.warmup,
                    budget_s=cfg.budget_s, min_repeats=2)
        per_blur: dict[int, list[dict[str, float]]] = {b: [] for b in cfg.blurs}
        for seed in range(cfg.seeds):
            raw = ssao(replace(p, seed=seed))
            for blur in cfg.blurs:
                ao = raw if blur < 2 else impl.denoise(raw, win.mask, blur)
                a = np.asarray(impl.to_numpy(ao), dtype=np.float64)[win.crop]
                per_blur[blur].append(error_stats(a, refs[radius]))
        for blur in cfg.blurs:
            ms = t.median_ms + (denoise_t.median_ms if blur >= 2 else 0.0)
            rows.append({
                "backend": backend.name, "device": backend.device, "radius": radius,
                "method": p.method, "slices": p.slices if p.method == "horizon" else None,
                "steps": p.steps if p.method == "horizon" else None,
                "samples": p.samples if p.method != "horizon" else None, "taps": p.taps,
                "blur": blur, "preset": label(p, blur), "pixels": pixels, "time_ms": ms,
                "ms_per_mp": ms / (pixels / 1e6), "repeats": t.repeats, "clock": t.clock,
                "ssao": {"median_ms": t.median_ms, **t.spread_dict()},
                **({"denoise": {"median_ms": denoise_t.median_ms, **denoise_t.spread_dict()}}
                   if blur >= 2 else {}),
                **_summary(per_blur[blur]),
            })
    return rows


def _mark_fronts(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Set each row's ``front`` flag; return the front (fastest first) per backend and R."""
    fronts: dict[str, Any] = {}
    for name in dict.fromkeys(r["backend"] for r in rows):
        fronts[name] = {}
        for radius in dict.fromkeys(r["radius"] for r in rows):
            mine = [r for r in rows if r["backend"] == name and r["radius"] == radius]
            idx = significant_front([(r["time_ms"], r["rmse_mean"], r["rmse_std"])
                                     for r in mine])
            for i, r in enumerate(mine):
                r["front"] = i in idx
            fronts[name][f"R={radius:g}"] = [
                mine[i]["preset"] for i in sorted(idx, key=lambda i: mine[i]["time_ms"])]
    return fronts


STYLE = {"horizon": ("tab:green", "o"), "hemisphere": ("tab:blue", "s"),
         "sao": ("tab:orange", "^")}


def _plot_backend(rows: list[dict[str, Any]], name: str, path: Path) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    mine = [r for r in rows if r["backend"] == name]
    radii = list(dict.fromkeys(r["radius"] for r in mine))
    fig, axes = plt.subplots(1, len(radii), figsize=(5.4 * len(radii), 4.6), squeeze=False,
                             constrained_layout=True)
    for ax, radius in zip(axes[0], radii, strict=True):
        here = [r for r in mine if r["radius"] == radius]
        for method, (colour, marker) in STYLE.items():
            for blur, fill in ((0, colour), (4, "none")):
                pts = sorted((r["ms_per_mp"], r["rmse_mean"], r["rmse_std"]) for r in here
                             if r["method"] == method and r["blur"] == blur)
                if not pts:
                    continue
                xs, ys, es = zip(*pts, strict=True)
                ax.errorbar(xs, ys, yerr=es, fmt=marker, ms=4, color=colour, mfc=fill,
                            elinewidth=0.8, capsize=1.5, ls="none",
                            label=f"{method}" + (", 4×4 box" if blur else ""))
        front = sorted((r["ms_per_mp"], r["rmse_mean"]) for r in here if r["front"])
        if front:
            fx, fy = zip(*front, strict=True)
            ax.step(fx, fy, where="post", color="k", lw=0.8, alpha=0.6, label="front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("SSAO time, ms per megapixel")
        ax.set_ylabel("RMSE vs ray-traced AO (mean ± std, 8 seeds)")
        ax.set_title(f"R = {radius:g} px", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{name}: error against run time, built-in fur, height scale 24 px",
                 fontsize=10)
    return save_figure(path, fig)


def _reference(height: np.ndarray, cfg: ErrorConfig, radius: float, region: tuple[int, ...],
               seed: int, show: bool) -> np.ndarray:
    bar = None
    if show:
        try:
            from tqdm import tqdm

            bar = tqdm(total=cfg.crop * cfg.crop, desc=f"reference AO, R = {radius:g}",
                       leave=False, unit="px")
        except ImportError:
            bar = None
    ref = reference_ao(height, height_scale=cfg.height_scale, radius=radius, rays=cfg.rays,
                       step=cfg.step, edge=EDGE, region=region, seed=seed,  # type: ignore[arg-type]
                       progress=bar.update if bar is not None else None)
    if bar is not None:
        bar.close()
    return ref


def _checks(height: np.ndarray, refs: dict[float, np.ndarray], cfg: ErrorConfig,
            region: tuple[int, ...], show: bool) -> dict[str, Any]:
    """The reference's own noise (two ray seeds) and converged horizon vs the reference, at
    the middle radius, NumPy float64."""
    radius = cfg.radii[len(cfg.radii) // 2]
    other = _reference(height, cfg, radius, region, 1, show)
    noise = float(np.sqrt(np.mean((other - refs[radius]) ** 2)) / math.sqrt(2.0))
    b64 = backends.get("numpy", "float64")
    image, _ = fur_image(cfg.size, cfg.size)
    win = _window(b64, image, cfg)
    s, m = cfg.converged
    p = SSAOParams(method="horizon", slices=s, steps=m, radius=radius,
                   height_scale=cfg.height_scale, blur=0)
    ao = b64.impl.ssao(win.depth, win.normals, win.mask, Camera.orthographic(), p,
                       samples_for(p), "clamp")
    conv = error_stats(np.asarray(ao)[win.crop], refs[radius])
    return {"radius": radius, "reference_noise_rmse": noise,
            "horizon_converged": {"slices": s, "steps": m, **conv}}


def run_error(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
              show: bool = True) -> dict[str, Any]:
    """Run the sweep; write error.json, error.csv and one PNG per backend."""
    load0 = load_average()
    cfg = ErrorConfig.quick() if quick else ErrorConfig()
    chosen = select_backends(backend_names)
    image, _ = fur_image(cfg.size, cfg.size)
    lo = (cfg.size - cfg.crop) // 2
    region = (lo, lo + cfg.crop, lo, lo + cfg.crop)
    log(f"error: {cfg.size}² fur, crop {cfg.crop}², R in {cfg.radii}, {cfg.seeds} seeds, "
        "backends " + ", ".join(b.name for b in chosen))
    b64 = backends.get("numpy", "float64")
    height = np.asarray(device_scene(b64, image, SSAOParams()).height, dtype=np.float64)
    refs = {r: _reference(height, cfg, r, region, 0, show) for r in cfg.radii}
    checks = _checks(height, refs, cfg, region, show)
    rows: list[dict[str, Any]] = []
    for backend in chosen:
        rows += _sweep_backend(backend, image, refs, cfg, show)
    fronts = _mark_fronts(rows)
    figures = [p.name for name in fronts
               if (p := _plot_backend(rows, name, out / f"error_{_slug(name)}.png"))]
    result = {
        "benchmark": "error", "quick": quick,
        "config": {**{k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in cfg.__dict__.items()},
                   "texture": f"built-in fur {cfg.size}×{cfg.size} (seed 0), height = L*/100",
                   "edge": EDGE, "crop_region_y0_y1_x0_x1": list(region),
                   "reference": f"ray-marched AO, M = {cfg.rays} cosine-weighted rays from the "
                                f"surface (bias 0), steps {cfg.step} px, exact test at R",
                   "spread": "standard deviation over the kernel seeds 0..seeds-1",
                   "front": "no other preset is as fast and better by more than both spreads",
                   "timing": "median SSAO time of the crop (other pixels masked), per MP"},
        "machine": machine(load0),
        "backends": [backend_info(b) for b in chosen],
        "registry": registry(),
        "reference_ao_mean": {f"R={r:g}": float(np.mean(a)) for r, a in refs.items()},
        "checks": checks, "fronts": fronts, "rows": rows, "figures": figures,
    }
    write_json(out / "error.json", result)
    write_csv(out / "error.csv", [{k: v for k, v in r.items() if k != "rmse_seeds"}
                                  for r in rows])
    for name, per_r in fronts.items():
        for key, front in per_r.items():
            log(f"  front on {name}, {key}: " + "; ".join(front))
    return result


def _shown(r: dict[str, Any]) -> bool:
    """The rows of the doc tables: every raw preset, the box only for a few."""
    if r["blur"] < 2:
        return True
    if r["method"] == "horizon":
        return (r["slices"], r["steps"]) in ((4, 8), (16, 32))
    return r["samples"] in (16, 64)


def error_md(result: dict[str, Any], backend: str | None = None) -> str:
    """Markdown tables, one per radius: each preset's error (mean ± std over the seeds, from
    ``backend``, default the first) and its time on every backend (★: on that backend's
    front). The errors of the backends agree to about 1e-4 in RMSE."""
    rows = result["rows"]
    names = list(dict.fromkeys(r["backend"] for r in rows))
    backend = backend or names[0]
    by = {(r["backend"], r["radius"], r["preset"]): r for r in rows}
    out = []
    for radius in dict.fromkeys(r["radius"] for r in rows):
        head = ["preset", "taps", "RMSE (mean ± std)", "mean error", "p99 \\|ΔA\\|", "corr."]
        head += [f"{n} ms/MP" for n in names]
        lines = ["| " + " | ".join(head) + " |",
                 "| --- |" + " ---: |" * (len(head) - 1)]
        for r in rows:
            if r["backend"] != backend or r["radius"] != radius or not _shown(r):
                continue
            times = []
            for n in names:
                other = by.get((n, radius, r["preset"]))
                times.append("–" if other is None else
                             f"{other['ms_per_mp']:.0f}{' ★' if other['front'] else ''}")
            lines.append("| " + " | ".join([
                r["preset"], str(r["taps"]), f"{r['rmse_mean']:.4f} ± {r['rmse_std']:.4f}",
                f"{r['mean_mean']:+.4f}", f"{r['p99_abs_mean']:.3f}", f"{r['corr_mean']:.3f}",
                *times]) + " |")
        out.append(f"R = {radius:g} px (errors from {backend}):\n\n" + "\n".join(lines))
    return "\n\n".join(out)


def error_summary_md(result: dict[str, Any]) -> str:
    """The front of each backend at each radius, and the checks of the reference."""
    lines = [f"- {name}, {key}: {'; '.join(front)}"
             for name, per in result["fronts"].items() for key, front in per.items()]
    c = result["checks"]
    conv = c["horizon_converged"]
    lines += ["", f"Reference noise (two ray seeds, R = {c['radius']:g} px): RMSE "
              f"{c['reference_noise_rmse']:.4f}. Horizon S = {conv['slices']}, M = "
              f"{conv['steps']} (NumPy float64) against the reference: RMSE {conv['rmse']:.4f}, "
              f"mean {conv['mean']:+.4f}, p99 {conv['p99_abs']:.4f}."]
    return "\n".join(lines)


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)

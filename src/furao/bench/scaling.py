"""How cost grows: time against pixels (0.25 … 8 MP) and against N, with log-log slopes."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..params import PAPER_PRESET
from .common import (
    SAMPLE_COUNTS,
    device_scene,
    run_ao,
    select_backends,
    size_for_megapixels,
    tiled_fur,
)
from .meta import backend_info, load_average, machine, record, registry
from .output import have_matplotlib, log, progress, save_figure, write_csv, write_json
from .timing import measure


@dataclass(frozen=True)
class ScalingConfig:
    """Sizes of one scaling run."""

    megapixels: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
    samples: tuple[int, ...] = SAMPLE_COUNTS
    n_megapixels: float = 0.25
    """Frame size of the sweep over N."""
    repeats: int = 10
    warmup: int = 1
    budget_s: float = 15.0
    min_repeats: int = 3

    @classmethod
    def quick(cls) -> ScalingConfig:
        return cls(megapixels=(0.01, 0.02, 0.04), samples=(4, 16, 64), n_megapixels=0.01,
                   repeats=3, warmup=1, budget_s=1.0)


def loglog_slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x (cost ∝ x^slope)."""
    if len(x) < 2:
        return float("nan")
    return float(np.polyfit(np.log(np.asarray(x)), np.log(np.asarray(y)), 1)[0])


def _plot(rows: list[dict[str, Any]], path: Path) -> Path | None:
    if not have_matplotlib():
        return None
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    for (name, stage), group in _groups(rows, "pixels").items():
        xs = [r["megapixels"] for r in group]
        ys = [r["time_ms"] for r in group]
        ax1.plot(xs, ys, marker="o", ms=3,
                 label=f"{name} {stage} (slope {loglog_slope(xs, ys):.2f})")
    for (name, stage), group in _groups(rows, "samples").items():
        xs = [r["samples"] for r in group]
        ys = [r["time_ms"] for r in group]
        ax2.plot(xs, ys, marker="o", ms=3,
                 label=f"{name} {stage} (slope {loglog_slope(xs, ys):.2f})")
    for ax, xl in ((ax1, "megapixels (N = 64)"), (ax2, "kernel size N")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xl)
        ax.set_ylabel("time, ms (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    from matplotlib.ticker import NullFormatter

    for ax, key in ((ax1, "megapixels"), (ax2, "samples")):
        ticks = sorted({r[key] for r in rows if r["sweep"] == ("pixels" if key == "megapixels"
                                                                 else "samples")})
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{v:.3g}" for v in ticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax1.set_title("SSAO and L* against frame size", fontsize=9)
    ax2.set_title(f"SSAO against N, frame of {rows[-1]['megapixels']:.2f} MP", fontsize=9)
    return save_figure(path, fig)


def _groups(rows: list[dict[str, Any]], sweep: str) -> dict[tuple[str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        if r["sweep"] == sweep:
            groups.setdefault((r["backend"], r["stage"]), []).append(r)
    return groups


def run_scaling(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
                show: bool = True) -> dict[str, Any]:
    """Run both sweeps; write scaling.json, scaling.csv and scaling.png; print the slopes."""
    load0 = load_average()
    cfg = ScalingConfig.quick() if quick else ScalingConfig()
    chosen = select_backends(backend_names)
    base = PAPER_PRESET
    kw: dict[str, Any] = {"repeats": cfg.repeats, "warmup": cfg.warmup, "budget_s": cfg.budget_s,
          "min_repeats": cfg.min_repeats}
    log(f"scaling: {cfg.megapixels} MP at N = {base.samples}; N in {cfg.samples} at "
        f"{cfg.n_megapixels} MP; backends " + ", ".join(b.name for b in chosen))
    rows: list[dict[str, Any]] = []
    for backend in chosen:
        impl = backend.impl
        jobs = [("pixels", mp, base.samples) for mp in cfg.megapixels] + \
               [("samples", cfg.n_megapixels, n) for n in cfg.samples]
        scene = None
        scene_mp = None
        for sweep, mp, n in progress(jobs, desc=f"scaling {backend.name}", enabled=show):
            width, height = size_for_megapixels(mp)
            if scene_mp != mp:
                scene = None  # free the previous size first
                scene = device_scene(backend, tiled_fur(width, height), base)
                scene_mp = mp
            assert scene is not None
            stages: list[tuple[str, Any]] = []
            if sweep == "pixels":
                img = scene.image
                stages.append(("lstar", lambda img=img, impl=impl: impl.lab(
                    img, linear=False, lstar_only=True)))
            p = replace(base, samples=n, blur=0)
            stages.append(("ssao_hemisphere", lambda p=p, s=scene: run_ao(s, p, denoise=False)))
            if sweep == "samples":
                q = replace(p, method="sao")
                stages.append(("ssao_sao", lambda q=q, s=scene: run_ao(s, q, denoise=False)))
            for stage, fn in stages:
                t = measure(fn, impl=impl, **kw)
                rows.append({"backend": backend.name, "device": backend.device, "sweep": sweep,
                             "stage": stage, "width": width, "height": height,
                             "megapixels": width * height / 1e6, "samples": n,
                             "time_ms": t.median_ms, **t.spread_dict(), "repeats": t.repeats,
                             "clock": t.clock, "note": t.note})
        scene = None
    slopes: dict[str, dict[str, float]] = {}
    for sweep, xkey in (("pixels", "megapixels"), ("samples", "samples")):
        for (name, stage), group in _groups(rows, sweep).items():
            slope = loglog_slope([r[xkey] for r in group], [r["time_ms"] for r in group])
            slopes.setdefault(name, {})[f"{stage} vs {sweep}"] = slope
            log(f"  {name:<12} {stage:<16} time ∝ {sweep}^{slope:.3f}")
    figure = _plot(rows, out / "scaling.png")
    result = {
        "benchmark": "scaling",
        "quick": quick,
        "config": {**{k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in cfg.__dict__.items()},
                   "texture": "built-in fur, a tileable 1024² tile repeated to size",
                   "ssao": {**record(base), "blur": 0},
                   "fit": "least squares of log(time) on log(x) over every point"},
        "machine": machine(load0),
        "backends": [backend_info(b) for b in chosen],
        "registry": registry(),
        "slopes": slopes,
        "rows": rows,
        "figures": [figure.name] if figure is not None else [],
    }
    write_json(out / "scaling.json", result)
    write_csv(out / "scaling.csv", rows)
    return result

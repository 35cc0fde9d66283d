"""Horizon AO (the default S = 2, M = 16, and S = 4, M = 8) beside the hemisphere SSAO (N = 64)
at Full HD on one GPU, each with the kernel the library chooses, and the horizon rows of
:data:`PLAIN_ROWS` again with the other horizon kernels.

Times the raw SSAO kernel of each preset on Warp (CUDA: a CUDA graph of ``--reps`` launches
replayed ``--replays`` times, timed with CUDA events; median per launch) and on OpenCL
(device time: the summed kernel profiling events of each call; call time: queue markers
around it; and the back-to-back span of the stage table; medians of ``--repeats`` calls after
warm-up), on the same texture
view of the built-in fur (tiled to the frame), and checks each result against the NumPy
float64 reference on a central crop computed in the same run (same float32 inputs). Presets:
the library defaults (radius and height scale relative to the frame: 4.6875 % and 9.375 % of
its shorter side) and the fixed R = 12 px, height scale 24 px of the paper's comparison.

    python benchmarks/bench_horizon_gpu.py --out DIR                       (GPU machine)
    python benchmarks/bench_horizon_gpu.py --warp warp:cpu --opencl pocl \\
        --width 320 --height 180 --out DIR                                 (a CPU smoke run)

Writes ``horizon_gpu_<device>.json`` (machine, devices, versions, medians, checks) to --out.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from furao import backends
from furao.backends.base import z0_for
from furao.bench.common import FULL_HD, PAPER_MS, tiled_fur
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import log, write_json
from furao.bench.timing import graph_times, measure, measure_stage
from furao.params import Camera, SSAOParams
from furao.sampling import samples_for

EDGE = "wrap"
CROP = 192


def presets(width: int, height: int) -> dict[str, SSAOParams]:
    default = SSAOParams().in_pixels(width, height)
    fixed = dict(radius=12.0, height_scale=24.0)
    return {
        "horizon S=2 M=16 (default)": default,
        "horizon S=4 M=8 (default lengths)": replace(default, slices=4, steps=8),
        "hemisphere N=64 (default lengths)": replace(default, method="hemisphere", samples=64),
        "horizon S=2 M=16, R=12 px": replace(default, **fixed),
        "horizon S=4 M=8, R=12 px": replace(default, slices=4, steps=8, **fixed),
        "hemisphere N=64, R=12 px": replace(default, method="hemisphere", samples=64,
                                            **fixed),
    }


#: Rows timed again with the other horizon kernels: Warp's column-class kernel over global
#: memory (``ssao="classes"``, the CPU's default) and the plain kernel on both backends
#: (``ssao="plain"`` / ``ssao_tile="global"``, the one-pixel-a-thread kernel the class
#: kernels replaced as the orthographic default).
PLAIN_ROWS = ("horizon S=4 M=8 (default lengths)", "horizon S=2 M=16 (default)")


def surface(backend: Any, image: np.ndarray, scale: float) -> tuple[Any, Any]:
    impl = backend.impl
    dev = backend.prepare_image(image)
    lstar, _ = impl.lab(dev, linear=False, lstar_only=True)
    h = impl.height(lstar, invert=False, normalize=False)
    depth, normals = impl.texture_surface(h, height_scale=scale, z0=z0_for(scale), edge=EDGE)
    impl.synchronize()
    return depth, normals


def warp_graph_ms(backend: Any, run: Any, reps: int, replays: int) -> dict[str, Any]:
    """Median device ms per launch of ``run()`` from CUDA-graph replays (CUDA, the shared
    :func:`furao.bench.timing.graph_times`), and the median wall time of synchronised single
    calls (on Warp's CPU the only figure)."""
    impl = backend.impl
    device = impl.wp_device
    calls = measure(run, impl=impl, repeats=replays, warmup=3, use_events=False)
    if not device.is_cuda:
        return {"device_ms": None, "call_ms": calls.median_ms,
                "clock": "host wall time (no CUDA)", "launches": replays}
    graph = graph_times(run, device, replays, reps)
    if not graph.samples_s:
        raise RuntimeError(graph.note)
    return {"device_ms": graph.median_ms, "min_device_ms": min(graph.samples_s) * 1e3,
            "call_ms": calls.median_ms, "clock": "CUDA graph replay, CUDA events",
            "launches": reps * replays}


def opencl_ms(backend: Any, run: Any, repeats: int) -> dict[str, Any]:
    """Call time on the queue's markers, device time as the summed kernel events of the
    same calls, and the back-to-back span (the stage table's clocks)."""
    t, d = measure_stage(run, impl=backend.impl, repeats=repeats, warmup=3)
    return {"device_ms": d.median_ms, "call_ms": t.median_ms,
            "span_ms": d.extra.get("device_span_ms"),
            "clock": f"call: {t.clock}; device: {d.clock}", "launches": t.repeats}


def check(backend: Any, depth: Any, normals: Any, params: SSAOParams, got: np.ndarray,
          reference: Any) -> dict[str, Any]:
    """``got`` against NumPy float64 on the same float32 inputs, on a central crop."""
    d = np.asarray(backend.impl.to_numpy(depth), dtype=np.float64)
    n = np.asarray(backend.impl.to_numpy(normals), dtype=np.float64)
    h, w = d.shape
    y0, x0 = max(0, (h - CROP) // 2), max(0, (w - CROP) // 2)
    crop = (slice(y0, y0 + min(CROP, h)), slice(x0, x0 + min(CROP, w)))
    mask = np.ones((h, w), dtype=np.uint8)
    mask[crop] = 0
    want = reference.ssao(d, n, params, camera=Camera.orthographic(), mask=mask, edge=EDGE)
    diff = np.abs(got[crop].astype(np.float64) - want[crop])
    return {"pixels": int(diff.size), "share_within_1e-3": float(np.mean(diff <= 1e-3)),
            "mean_abs_da": float(diff.mean()), "max_abs_da": float(diff.max()),
            "spec_ok": bool(np.mean(diff <= 1e-3) >= 0.995 and diff.mean() <= 1e-4)}


def run_backend(name: str, image: np.ndarray, args: argparse.Namespace,
                reference: Any) -> dict[str, Any]:
    others = ({"class kernel": backends.WarpOptions(ssao="classes"),
               "plain kernel": backends.WarpOptions(ssao="plain")} if name.startswith("warp")
              else {"plain kernel": backends.OpenCLOptions(ssao_tile="global")})
    h, w = image.shape[:2]
    rows: dict[str, Any] = {}
    table = presets(w, h)
    runs: list[tuple[str, SSAOParams, Any]] = [(label, params, None)
                                               for label, params in table.items()]
    runs += [(f"{label}, {kernel}", table[label], options) for label in PLAIN_ROWS
             for kernel, options in others.items()]
    for label, params, options in runs:
        try:
            rows[label] = run_row(name, image, args, reference, params, options)
        except Exception as exc:  # noqa: BLE001 - one kernel failing must not cost the rest
            rows[label] = {"error": f"{type(exc).__name__}: {exc}"[:2000]}
            log(f"{name:14s} {label:36s} failed: {rows[label]['error'][:300]}")
            continue
        dev = rows[label]["device_ms"]
        log(f"{name:14s} {label:36s} device {dev if dev is not None else float('nan'):.4f} ms"
            f"  call {rows[label]['call_ms']:.4f} ms  within 1e-3: "
            f"{rows[label]['check_vs_numpy_float64']['share_within_1e-3']:.4f}")
    return {"backend": backend_info(backends.get(name, "float32")), "presets": rows}


def run_row(name: str, image: np.ndarray, args: argparse.Namespace, reference: Any,
            params: SSAOParams, options: Any) -> dict[str, Any]:
    """One preset on one kernel: its times, the kernel's name and its check."""
    h, w = image.shape[:2]
    cam = Camera.orthographic()
    backend = backends.get(name, "float32", options=options)
    impl = backend.impl
    depth, normals = surface(backend, image, float(params.height_scale))
    samples = samples_for(params)
    if name.startswith("warp"):
        out = impl._empty((h, w))

        def run(p: SSAOParams = params, s: Any = samples, o: Any = out,
                d: Any = depth, n: Any = normals, be: Any = impl) -> None:
            be.ssao_into(d, n, None, cam, p, s, EDGE, o)

        timing = warp_graph_ms(backend, run, args.reps, args.replays)
        got = impl.to_numpy(out)
    else:
        def run(p: SSAOParams = params, s: Any = samples, d: Any = depth,
                n: Any = normals, be: Any = impl) -> Any:
            return be.ssao(d, n, None, cam, p, s, EDGE)

        timing = opencl_ms(backend, run, args.repeats)
        got = impl.to_numpy(run())
    kernel = impl.explain_ssao(cam, params, EDGE, False, (h, w))
    return {**timing, "kernel": kernel, "radius_px": float(params.radius),
            "height_scale_px": float(params.height_scale), "taps": params.taps,
            "check_vs_numpy_float64": check(backend, depth, normals, params, got,
                                            reference)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--warp", default="warp:cuda:0", help="Warp backend ('none' to skip)")
    p.add_argument("--opencl", default="nvidia",
                   help="OpenCL device name or substring ('none' to skip)")
    p.add_argument("--width", type=int, default=FULL_HD[0])
    p.add_argument("--height", type=int, default=FULL_HD[1])
    p.add_argument("--reps", type=int, default=20, help="launches per CUDA graph")
    p.add_argument("--replays", type=int, default=30)
    p.add_argument("--repeats", type=int, default=30, help="OpenCL timed calls")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    load0 = load_average()
    image = tiled_fur(args.width, args.height)
    reference = backends.get("numpy", "float64")
    names = [n for n in (args.warp, None if args.opencl == "none" else
                         (args.opencl if args.opencl.startswith("opencl")
                          else f"opencl:{args.opencl}")) if n and n != "none"]
    result: dict[str, Any] = {
        "benchmark": "horizon_gpu", "machine": machine(load0), "size": [args.width, args.height],
        "paper_ssao_ms": PAPER_MS["ssao"], "edge": EDGE,
        "goal": "horizon S=4 M=8 (and the default S=2 M=16) <= 0.10 ms device time "
                "(Warp, H100); OpenCL within 1.5x",
        "runs": {},
    }
    partial = args.out / "horizon_gpu_partial.json"  # what is done, should a later one hang
    for name in names:
        result["runs"][name] = run_backend(name, image, args, reference)
        write_json(partial, result)
    device = "_".join(r["backend"].get("device", n) for n, r in result["runs"].items())
    slug = "".join(c if c.isalnum() else "_" for c in device)[:80]
    path = write_json(args.out / f"horizon_gpu_{slug}.json", result)
    partial.unlink(missing_ok=True)
    log(f"wrote {path}")
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

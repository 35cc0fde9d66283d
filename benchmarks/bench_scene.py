"""Scene benchmarks: a full mesh frame (ray-cast G-buffer + all shading) per backend, and
"a model covering a quarter of the frame costs about a quarter" (see docs/scenes.md).

CPU mode (default): every available backend (or ``--backends``), at ``--size`` (default
640x360), N = 64, texture stages kept (as in a turntable): the framed sphere, a close-up
that covers the frame, and a camera-facing plane covering the whole frame / exactly a
quarter of it. Writes ``bench_scene_cpu.json`` to ``--out``.

GPU mode (``--gpu``): one Warp CUDA backend (``--backend``, default ``warp:cuda:0``), Full HD,
N = 64, a 100k-triangle UV sphere (``--triangles``). Each scene is timed with CUDA events
three ways — through :func:`furao.scene.render_scene` (the pipeline, which synchronises
between stages), as the bare launch sequence, and as one CUDA graph of that sequence — plus
a per-step breakdown, the quarter-coverage ratio, and a correctness check against the NumPy
caster and the NumPy float64 backend on a small frame. Writes ``bench_scene_gpu.json`` and
the frame as ``scene_gpu_frame.png``; ``--with-cpu`` adds the CPU backends' figures at the
same size on the same machine.

    python benchmarks/bench_scene.py --out benchmarks/results
    python benchmarks/bench_scene.py --gpu --out DIR [--with-cpu]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import furao
from furao import PhongComposite, SSAOParams, backends
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import log, write_json
from furao.bench.timing import Timing, measure
from furao.io import write_png
from furao.pipeline import as_display
from furao.sampling import samples_for
from furao.scene import (
    LookAtCamera,
    MeshView,
    Scene,
    parse_size,
    plane,
    raycast,
    raycast_warp,
    render_scene,
    uv_sphere,
)

FOV_Y = 35.0
PLANE_DISTANCE = 2.0


def sphere_of(triangles: int) -> furao.scene.Mesh:
    """A UV sphere with at least ``triangles`` triangles ((rings − 1)·2·segments)."""
    rings = max(2, math.ceil(math.sqrt(triangles / 2.0)) + 1)
    segments = max(3, math.ceil(triangles / (2.0 * (rings - 1))))
    return uv_sphere(1.0, rings=rings, segments=segments)


def scenes(width: int, height: int, mesh: furao.scene.Mesh) -> dict[str, Scene]:
    """The benchmark scenes: framed and close-up sphere; planes covering all / a quarter."""
    cam = LookAtCamera(eye=(0.0, 0.0, PLANE_DISTANCE), fov_y=FOV_Y, width=width, height=height)
    half_h = PLANE_DISTANCE * math.tan(math.radians(FOV_Y) / 2.0)
    half_w = half_h * width / height
    return {
        "sphere": Scene.of(mesh, width=width, height=height, fov_y=FOV_Y),
        "sphere close-up": Scene.of(mesh, width=width, height=height, fov_y=FOV_Y, fill=3.0),
        "plane, full frame": Scene(plane(4.0 * half_w, 4.0 * half_h), cam),
        "plane, quarter": Scene(plane(half_w, half_h), cam),
    }


def frame_timing(be: backends.Backend, hm: furao.HeightMap, scene: Scene, ssao: SSAOParams,
                 phong: PhongComposite, repeats: int, budget_s: float) -> tuple[Timing, Any]:
    """Median time of a whole frame through render_scene (texture stages already kept)."""
    result: dict[str, Any] = {}

    def frame() -> None:
        result["r"] = render_scene(hm, scene, ssao, phong, ("composite",), be, to_numpy=False)

    timing = measure(frame, impl=be.impl, repeats=repeats, warmup=1, budget_s=budget_s)
    return timing, result["r"]


def run_cpu(args: argparse.Namespace) -> dict[str, Any]:
    load_start = load_average()
    width, height = parse_size(args.size)
    names = args.backends.split(",") if args.backends else backends.available()
    mesh = sphere_of(args.triangles)
    ssao = SSAOParams(samples=args.samples, method=args.method)
    phong = PhongComposite()
    hm = furao.HeightMap.from_sample(512, 0)
    rows = []
    for name in names:
        be = backends.get(name)
        log(f"{be.name}: warm-up")
        sc = scenes(width, height, mesh)
        render_scene(hm, sc["sphere"], ssao, phong, ("composite",), be)
        for label, scene in sc.items():
            timing, res = frame_timing(be, hm, scene, ssao, phong, args.repeats, args.budget)
            caster = furao.scene.default_caster(be.name)
            cast = measure(lambda scene=scene, caster=caster: raycast(scene.mesh, scene.frame(),
                                                                      caster),
                           repeats=max(1, args.repeats // 2), warmup=1)
            coverage = scene.gbuffer(caster).coverage
            row = {"backend": be.name, "scene": label, "width": width, "height": height,
                   "triangles": scene.mesh.triangle_count, "coverage": coverage,
                   "frame_ms": timing.median_ms, "clock": timing.clock,
                   "gbuffer_ms": cast.median_ms, "caster": caster,
                   "stages_ms": {k: v * 1e3 for k, v in res.timings.items()},
                   "frame": timing.as_dict()}
            rows.append(row)
            log(f"  {label:<18} coverage {coverage:6.1%}  frame {timing.median_ms:9.1f} ms  "
                f"(G-buffer {cast.median_ms:.1f} ms by {caster})")
    return {"mode": "cpu", "machine": machine(load_start), "samples": args.samples,
            "method": args.method, "rows": rows, "quarter": quarter_ratios(rows),
            "backends": [backend_info(backends.get(n)) for n in names]}


def quarter_ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Frame time of the quarter plane over the full plane, per backend (and method); on the
    GPU also the ratio of the CUDA-graph times (device work only, "… graph")."""
    out = {}
    for r in rows:
        if r["scene"] == "plane, quarter":
            key = r["backend"] + (f" {r['method']}" if "method" in r else "")
            full = next(f for f in rows if f["scene"] == "plane, full frame"
                        and f["backend"] == r["backend"] and f.get("method") == r.get("method"))
            out[key] = r["frame_ms"] / full["frame_ms"]
            if r.get("graph_ms") and full.get("graph_ms"):
                out[f"{key} graph"] = r["graph_ms"] / full["graph_ms"]
    return out


# -- GPU ------------------------------------------------------------------------------------


def frame_launches(be: backends.Backend, hm: furao.HeightMap, scene: Scene,
                   ssao: SSAOParams, phong: PhongComposite) -> dict[str, Callable[[], Any]]:
    """The bare launch sequence of one frame (nothing waits), and its steps one by one.

    ``ssao`` in world units, ``phong`` in view space; the texture results must be kept on
    ``hm`` for ``be`` (render once first).
    """
    impl = be.impl
    kept = hm.cache_for(be.name, be.precision)
    frame = scene.frame()
    device = impl.wp_device.alias
    gb = raycast_warp(scene.mesh, frame, device)
    samples = samples_for(ssao)
    view = MeshView(gbuffer=gb, uv_scale=scene.uv_scale)
    state: dict[str, Any] = {}

    def cast() -> None:
        raycast_warp(scene.mesh, frame, device, out=gb, sync=False)

    def surface() -> None:
        state["s"] = view.surface(be, kept["height"], None, ssao, hm.edge)

    def ao() -> None:
        s = state["s"]
        state["ao"] = impl.ssao(s.depth, s.normals, s.mask, s.camera, ssao, samples, s.edge)

    def denoise() -> None:
        state["ao"] = impl.denoise(state["ao"], state["s"].mask, ssao.blur)

    def albedo() -> None:
        state["albedo"] = state["s"].to_screen(kept["albedo"])

    def composite() -> None:
        s = state["s"]
        state["out"] = impl.composite(state["albedo"], state["ao"], s.normals, s.depth, s.mask,
                                      s.camera, phong)

    steps = {"ray-cast G-buffer": cast, "surface (height by uv, displace)": surface,
             "ssao": ao, "denoise": denoise, "albedo by uv": albedo, "composite": composite}
    if not ssao.denoises:
        del steps["denoise"]

    def whole() -> Any:
        for step in steps.values():
            step()
        return state["out"]

    return {"frame": whole, **steps}


def capture_graph(be: backends.Backend, run: Callable[[], Any]) -> tuple[Any, str]:
    """A CUDA graph of ``run`` on the backend's device, or (None, why not)."""
    import warp as wp

    device = be.impl.wp_device
    if not device.is_cuda:
        return None, "not a CUDA device"
    try:
        run()
        be.impl.synchronize()
        with wp.ScopedCapture(device=device) as capture:
            run()
        return capture.graph, ""
    except Exception as exc:  # noqa: BLE001 - report why the graph is unavailable
        return None, f"{type(exc).__name__}: {exc}"


def check_small(be: backends.Backend, hm: furao.HeightMap, mesh: furao.scene.Mesh,
                ssao: SSAOParams) -> dict[str, Any]:
    """The device caster against the NumPy caster, and the device shading against NumPy
    float64 on the same G-buffer (SPEC tolerances), on a small framed sphere."""
    scene = Scene.of(mesh, width=240, height=135, fov_y=FOV_Y)
    device = be.impl.wp_device.alias
    a = scene.gbuffer("numpy")
    b = scene.gbuffer(f"warp:{device}").numpy()
    both = (a.mask == 0) & (b.mask == 0)
    gb_view = MeshView(gbuffer=a, uv_scale=scene.uv_scale)
    world = scene.world_params(ssao, hm.shape)
    phong = scene.phong()
    got = furao.render(hm, world, phong, ("ao", "composite"), be, view=gb_view)
    ref = furao.render(hm, world, phong, ("ao", "composite"),
                       backends.get("numpy", "float64"), view=gb_view)
    live = a.mask == 0
    err = np.abs(got.ao - ref.ao)[live]
    return {"mask_mismatch": float(np.mean(a.mask != b.mask)),
            "depth_max_abs": float(np.abs(a.depth[both] - b.depth[both]).max()),
            "normal_min_cos": float(np.sum(a.normals[both] * b.normals[both], axis=1).min()),
            "ao_max_abs": float(err.max()), "ao_mean_abs": float(err.mean()),
            "ao_within_1e-3": float(np.mean(err <= 1e-3)),
            "composite_max_abs": float(np.abs(got.composite - ref.composite)[live].max())}


def run_gpu(args: argparse.Namespace) -> dict[str, Any]:
    import warp as wp

    load_start = load_average()
    width, height = parse_size(args.size)
    be = backends.get(args.backend or "warp:cuda:0")
    if not be.name.startswith("warp:"):
        raise SystemExit(f"--gpu needs a Warp backend, got {be.name}")
    mesh = sphere_of(args.triangles)
    hm = furao.HeightMap.from_sample(512, 0)
    out_dir = Path(args.out)
    rows = []
    checks = {}
    for method in args.methods.split(","):
        ssao = SSAOParams(samples=args.samples, method=method)
        checks[method] = check_small(be, hm, mesh, ssao)
        log(f"{be.name} {method}: check vs NumPy {checks[method]}")
        for label, scene in scenes(width, height, mesh).items():
            world = scene.world_params(ssao, hm.shape)
            phong = scene.phong()
            first = render_scene(hm, scene, ssao, None, ("composite",), be)
            if label == "sphere" and method == args.methods.split(",")[0]:
                write_png(out_dir / "scene_gpu_frame.png", as_display(first, "composite"))
            pipeline, res = frame_timing(be, hm, scene, ssao, None, args.repeats, args.budget)
            launches = frame_launches(be, hm, scene, world, phong)
            bare = measure(launches["frame"], impl=be.impl, repeats=args.repeats, warmup=3)
            graph, why = capture_graph(be, launches["frame"])
            graph_t = (measure(lambda graph=graph: wp.capture_launch(graph), impl=be.impl,
                               repeats=args.repeats, warmup=3) if graph is not None else None)
            steps = {}
            launches["frame"]()
            for name, step in launches.items():
                if name != "frame":
                    steps[name] = measure(step, impl=be.impl, repeats=args.repeats,
                                          warmup=2).median_ms
            coverage = scene.gbuffer(f"warp:{be.impl.wp_device.alias}").coverage
            row = {"backend": be.name, "device": be.device, "method": method, "scene": label,
                   "width": width, "height": height, "samples": args.samples,
                   "triangles": scene.mesh.triangle_count, "coverage": coverage,
                   "frame_ms": bare.median_ms, "clock": bare.clock,
                   "pipeline_ms": pipeline.median_ms,
                   "graph_ms": graph_t.median_ms if graph_t is not None else None,
                   "graph_note": why, "steps_ms": steps,
                   "pipeline_stages_ms": {k: v * 1e3 for k, v in res.timings.items()},
                   "timings": {"pipeline": pipeline.as_dict(), "launches": bare.as_dict(),
                               **({"graph": graph_t.as_dict()} if graph_t else {})}}
            rows.append(row)
            g = f"{graph_t.median_ms:.3f}" if graph_t is not None else f"n/a ({why})"
            log(f"  {label:<18} {coverage:6.1%}  launches {bare.median_ms:.3f} ms, graph {g}"
                f" ms, pipeline {pipeline.median_ms:.3f} ms ({bare.clock})")
    return {"mode": "gpu", "machine": machine(load_start), "backend": backend_info(be),
            "rows": rows, "quarter": quarter_ratios(rows), "checks": checks,
            "target": "full mesh frame <= 1 ms (Full HD, N = 64, 100k triangles)"}


def table(report: dict[str, Any]) -> str:
    """A Markdown table of a report's rows."""
    gpu = report["mode"] == "gpu"
    head = ("| backend | method | scene | coverage | frame ms | graph ms | pipeline ms |"
            if gpu else "| backend | scene | coverage | frame ms | G-buffer ms |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in report["rows"]:
        if gpu:
            graph = f"{r['graph_ms']:.3f}" if r["graph_ms"] is not None else "n/a"
            lines.append(f"| {r['backend']} | {r['method']} | {r['scene']} | "
                         f"{r['coverage']:.1%} | {r['frame_ms']:.3f} | {graph} | "
                         f"{r['pipeline_ms']:.3f} |")
        else:
            lines.append(f"| {r['backend']} | {r['scene']} | {r['coverage']:.1%} | "
                         f"{r['frame_ms']:.1f} | {r['gbuffer_ms']:.1f} ({r['caster']}) |")
    lines.append("")
    lines.append("quarter / full frame time: " + ", ".join(
        f"{k} {v:.2f}" for k, v in report["quarter"].items()))
    return "\n".join(lines)


def at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        return value
    return parse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gpu", action="store_true", help="the GPU benchmark (Warp CUDA)")
    p.add_argument("--out", default=str(Path("benchmarks") / "results"))
    p.add_argument("--size", default=None, help="frame WxH [640x360 CPU, 1920x1080 GPU]")
    p.add_argument("--backends", help="CPU mode: comma-separated names [all available]")
    p.add_argument("--backend", help="GPU mode: the Warp CUDA backend [warp:cuda:0]")
    p.add_argument("--triangles", type=at_least(1000), default=100_000,
                   help="UV sphere triangles, >= 1000 (a coarser sphere leaves the close-up "
                        "frame partly empty) [%(default)s]")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--method", default="hemisphere", help="CPU mode: SSAO estimator")
    p.add_argument("--methods", default="hemisphere,sao", help="GPU mode: estimators")
    p.add_argument("--repeats", type=at_least(1), default=None, help="[5 CPU, 50 GPU]")
    p.add_argument("--with-cpu", action="store_true",
                   help="GPU mode: also time the CPU backends at the same size (2 repeats)")
    p.add_argument("--budget", type=float, default=60.0,
                   help="seconds of timed runs per measurement, at most (fewer repeats)")
    args = p.parse_args(argv)
    args.size = args.size or ("1920x1080" if args.gpu else "640x360")
    args.repeats = args.repeats or (50 if args.gpu else 5)
    report = run_gpu(args) if args.gpu else run_cpu(args)
    if args.gpu and args.with_cpu:
        cpu = argparse.Namespace(**{**vars(args), "repeats": 2, "backends": ",".join(
            n for n in backends.available() if "cuda" not in n)})
        report["cpu"] = run_cpu(cpu)
    out = Path(args.out)
    path = write_json(out / f"bench_scene_{report['mode']}.json", report)
    text = table(report)
    if "cpu" in report:
        text += "\n\nCPU backends on the same machine:\n" + table(report["cpu"])
    print(text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

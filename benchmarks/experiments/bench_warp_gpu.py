"""Warp backend benchmark: Full HD, N = 64, texture view; each variant checked, then timed.

Every variant is first checked against the NumPy float64 backend (full frame for the
per-pixel stages, two corner windows for SSAO, whose reference is slow), then timed with CUDA
events: a CUDA graph holds ``--reps`` launches of the variant over rotating input sets (so
that the inputs do not sit in L2 and host launch latency is not measured), each graph replay
is timed, and the median over ``--replays`` replays divided by ``--reps`` is reported.
Kernels are compiled by the warm-up calls, never inside a timing.

    python benchmarks/bench_warp_gpu.py --out results_dir [--device warp:cuda:0]

Writes ``warp_<card>.json`` into ``--out`` and prints a table.
"""

from __future__ import annotations

import argparse
import platform
import re
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
import launch  # noqa: E402  (the variants of this folder)

import furao
from furao import Camera, PhongComposite, SSAOParams
from furao.backends import WarpOptions, get
from furao.backends.base import z0_for
from furao.backends.warp import WarpBackend
from furao.bench.meta import load_average, machine
from furao.bench.output import write_json
from furao.params import PAPER_PRESET
from furao.samples import fur
from furao.sampling import gaussian_weights, samples_for

H, W = 1080, 1920
SETS = 3
"""Input sets the timed graph rotates through (each SSAO set is 33 MB, so 3 exceed L2)."""
LSTAR_SETS = 8
"""Input sets for the L* stage (14.5 MB a set)."""
PRODUCT_SSAO = ("plain", "tiled", "fast", "quad")
"""SSAO kernel families the product offers as ``WarpOptions.ssao`` (timed beside "classes",
SAO's default, and this folder's "fast2" and "quadclass")."""
CLASS_CONFIGS = ((256, 3, 4), (512, 2, 4), (512, 2, 2), (256, 4, 2), (256, 4, 4))
"""Classes-kernel occupancy variants timed beside the default (threads, blocks/SM, unroll)."""
QUADCLASS_CONFIGS = (("params", 4), ("params", 3), ("params", 2), ("shared", 4))
"""Quadclass variants timed (sample table, blocks per SM); the first is the default."""


def hd_image(seed: int, shift: int) -> np.ndarray:
    """A Full-HD uint8 fur photo: the built-in 512² sample, tiled, rolled by ``shift``."""
    tile = fur(512, seed).image
    big = np.tile(tile, (H // 512 + 2, W // 512 + 2, 1))
    return np.ascontiguousarray(np.roll(big, (shift, 2 * shift), axis=(0, 1))[:H, :W])


def time_graph(device: Any, launch: Callable[[int], None], sets: int, reps: int,
               replays: int) -> dict[str, float]:
    """Median ms per launch of ``launch(set_index)`` (graph of ``reps`` launches).

    On the CPU (no graphs, no events) the wall time of single synchronised launches.
    """
    for i in range(sets):  # warm-up: compiles, caches device tables
        launch(i)
    wp.synchronize_device(device)
    if not device.is_cuda:
        walls = []
        for k in range(replays):
            t0 = time.perf_counter()
            launch(k % sets)
            wp.synchronize_device(device)
            walls.append((time.perf_counter() - t0) * 1e3)
        walls.sort()
        return {"median_ms": statistics.median(walls), "min_ms": walls[0],
                "p90_ms": walls[int(0.9 * (len(walls) - 1))],
                "single_launch_median_ms": statistics.median(walls), "launches": replays}
    with wp.ScopedCapture(device=device) as capture:
        for r in range(reps):
            launch(r % sets)
    start = wp.Event(device, enable_timing=True)
    stop = wp.Event(device, enable_timing=True)
    for _ in range(3):
        wp.capture_launch(capture.graph)
    times = []
    for _ in range(replays):
        wp.record_event(start)
        wp.capture_launch(capture.graph)
        wp.record_event(stop)
        wp.synchronize_event(stop)
        times.append(wp.get_event_elapsed_time(start, stop) / reps)
    # plain (non-graph) event timing of single launches, for comparison
    singles = []
    for k in range(replays):
        wp.record_event(start)
        launch(k % sets)
        wp.record_event(stop)
        wp.synchronize_event(stop)
        singles.append(wp.get_event_elapsed_time(start, stop))
    times.sort()
    return {"median_ms": statistics.median(times), "min_ms": times[0],
            "p90_ms": times[int(0.9 * (len(times) - 1))],
            "single_launch_median_ms": statistics.median(singles),
            "launches": reps * replays}


def ssao_runner(device: str, impl: WarpBackend, variant: str, qc: Any, params: SSAOParams,
                samples: Any, camera: Camera, edge: str,
                bufs: list[dict[str, Any]]) -> Callable[[int], None]:
    """``run(set_index)`` of one SSAO variant: a product kernel family (``WarpOptions``),
    "classes" (SAO's default), or this folder's "fast2" / "quadclass" (``qc``: its sample
    table and blocks per SM)."""
    if variant == "fast2":
        return lambda i: launch.ssao_fast2(impl, bufs[i]["depth"], bufs[i]["normals"], camera,
                                           params, samples, edge, bufs[i]["ao"],
                                           bufs[i]["padded"])
    if variant == "quadclass":
        table, blocks = qc
        return lambda i: launch.ssao_quadclass(
            impl, bufs[i]["depth"], bufs[i]["normals"], camera, params, samples, edge,
            bufs[i]["ao"], bufs[i]["padded"], table=table, blocks=blocks)
    chosen = impl if variant == "classes" else get(
        device, options=WarpOptions(ssao=variant)).impl

    def run(i: int) -> None:
        b = bufs[i]
        chosen.ssao_into(b["depth"], b["normals"], None, camera, params, samples, edge, b["ao"],
                         b["padded"])

    return run


def check(name: str, got: np.ndarray, want: np.ndarray, *, atol: float,
          hard_step: bool = False) -> dict[str, Any]:
    """Compare with the float64 reference; SPEC's hemisphere rule where ``hard_step``."""
    diff = np.abs(got.astype(np.float64) - want)
    ok_frac = float(np.mean(diff <= atol))
    if hard_step:
        ok = ok_frac >= 0.995 and float(diff.mean()) <= 1e-4
    else:
        ok = float(diff.max()) <= atol
    result = {"max_abs": float(diff.max()), "mean_abs": float(diff.mean()),
              "within_tol": ok_frac, "ok": bool(ok and np.all(np.isfinite(got)))}
    print(f"  check {name:<28} max {result['max_abs']:.2e} mean {result['mean_abs']:.2e} "
          f"within {ok_frac:.4f} {'OK' if result['ok'] else 'FAIL'}", flush=True)
    return result


def ssao_windows(ref: furao.backends.Backend, depth: np.ndarray, normals: np.ndarray,
                 got: np.ndarray, params: SSAOParams, edge: str, size: int) -> np.ndarray:
    """|ΔA| on two corner windows (image edges included), away from the windows' own cuts."""
    margin = int(np.ceil(params.radius)) + 3
    diffs = []
    for y0, x0 in ((0, 0), (H - size, W - size)):
        window = (slice(y0, y0 + size), slice(x0, x0 + size))
        want = ref.ssao(depth[window], normals[window], SSAOParams(
            samples=params.samples, radius=params.radius, method=params.method,
            bias=params.bias, intensity=params.intensity, power=params.power, blur=0,
            seed=params.seed), edge=edge)
        keep = (slice(0, size - margin), slice(0, size - margin)) if y0 == 0 else \
            (slice(margin, size), slice(margin, size))
        diffs.append((got[window][keep], want[keep]))
    return np.concatenate([d[0].ravel() for d in diffs]), \
        np.concatenate([d[1].ravel() for d in diffs])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    ap.add_argument("--device", default="warp:cuda:0")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--replays", type=int, default=50)
    ap.add_argument("--window", type=int, default=160, help="SSAO check window side, px")
    ap.add_argument("--edge", default="clamp", choices=["clamp", "wrap"])
    ap.add_argument("--size", default="1920x1080", help="W×H, e.g. 480x270 for a CPU run")
    ap.add_argument("--only", default="", metavar="REGEX",
                    help="time only the L*, SSAO and frame variants whose name matches")
    ap.add_argument("--class-configs", action="store_true",
                    help="also time the classes kernel's occupancy variants")
    args = ap.parse_args()
    global H, W
    W, H = (int(v) for v in args.size.lower().split("x"))

    t_start = time.time()
    load_start = load_average()
    backend = get(args.device)
    impl = backend.impl
    assert isinstance(impl, WarpBackend)
    dev = impl.wp_device
    ref = get("numpy", "float64")
    print(f"device {impl.device}  warp {wp.__version__}  furao {furao.__version__}", flush=True)
    results: dict[str, Any] = {
        "device": impl.device, "backend": impl.name, "warp": wp.__version__,
        "furao": furao.__version__, "python": platform.python_version(),
        "numpy": np.__version__, "size": [W, H], "samples": 64, "edge": args.edge,
        "reps_per_graph": args.reps, "replays": args.replays, "stages": {}, "checks": {},
    }
    stages: dict[str, Any] = results["stages"]
    only = re.compile(args.only)

    def wanted(name: str) -> bool:
        return only.search(name) is not None
    checks: dict[str, Any] = results["checks"]

    def record(name: str, timing: dict[str, float], target: float | None = None) -> None:
        timing = dict(timing)
        if target is not None:
            timing["target_ms"] = target
        stages[name] = timing
        print(f"  time  {name:<28} {timing['median_ms']:.4f} ms (graph median; single "
              f"{timing['single_launch_median_ms']:.4f})", flush=True)

    # -- inputs ----------------------------------------------------------------------------
    images_host = [hd_image(1, 37 * i) for i in range(LSTAR_SETS)]
    images = [impl.to_device(im) for im in images_host]
    lstar_out = [wp.empty((H, W), dtype=float, device=dev) for _ in range(LSTAR_SETS)]

    # -- L* ----------------------------------------------------------------------------------
    print("L* stage", flush=True)
    want_l = ref.lstar(images_host[0])
    # the product's 4-pixel kernel, and this folder's 16-pixel and word-reading kernels
    runs: list[tuple[str, Callable[..., None]]] = [
        ("lstar_vec4_lut", impl.lstar_into),
        ("lstar_vec16_lut", lambda im, out, linear: launch.lstar_x16(impl, im, out,
                                                                     linear=linear)),
        ("lstar_words1_lut", lambda im, out, linear: launch.lstar_words(impl, im, out,
                                                                        linear=linear))]
    for variant, lstar_run in runs:
        if not wanted(variant):
            continue
        lstar_out[0].fill_(float("nan"))  # a pixel left unwritten fails the check
        lstar_run(images[0], lstar_out[0], linear=False)
        checks[variant] = check(variant, lstar_out[0].numpy(), want_l, atol=1e-3)
        record(variant, time_graph(dev, lambda i, f=lstar_run: f(
            images[i], lstar_out[i], linear=False), LSTAR_SETS, args.reps,
            args.replays), 0.008)

    # -- texture-space stages and the surface -------------------------------------------------
    print("texture stages", flush=True)
    # the paper's frame (R = 12 px, height scale 24 px), as the stage table times it
    sigma, scale, edge = 2.0, PAPER_PRESET.height_scale, args.edge
    taps = impl.tap_array(gaussian_weights(sigma))
    bufs = []
    for i in range(SETS):
        bufs.append({
            "image": images[i], "lstar": wp.empty((H, W), dtype=float, device=dev),
            "ab": wp.empty((H, W, 2), dtype=float, device=dev),
            "height": wp.empty((H, W), dtype=float, device=dev),
            "rows": wp.empty((H, W), dtype=float, device=dev),
            "blurred": wp.empty((H, W), dtype=float, device=dev),
            "albedo": wp.empty((H, W, 3), dtype=float, device=dev),
            "depth": wp.empty((H, W), dtype=float, device=dev),
            "normals": wp.empty((H, W, 3), dtype=float, device=dev),
            "ao": wp.empty((H, W), dtype=float, device=dev),
            "ao_dn": wp.empty((H, W), dtype=float, device=dev),
            "rgb": wp.empty((H, W, 3), dtype=float, device=dev),
        })
    params = PAPER_PRESET
    phong = PhongComposite()
    camera = Camera.orthographic()
    apron = impl.tiled_apron(camera, params)
    for b in bufs:
        b["padded"] = wp.empty(impl.padded_shape((H, W), apron or 4), dtype=float, device=dev)

    def lab(i: int) -> None:
        b = bufs[i]
        impl.lab_into(b["image"], b["lstar"], b["ab"], linear=False)

    def height(i: int) -> None:
        impl.height_into(bufs[i]["lstar"], bufs[i]["height"], invert=False, normalize=False)

    def blur(i: int) -> None:
        b = bufs[i]
        impl.blur_into(b["lstar"], taps, edge, b["rows"], b["blurred"])

    def albedo(i: int) -> None:
        impl.albedo_into(bufs[i]["blurred"], bufs[i]["ab"], bufs[i]["albedo"])

    def surface(i: int) -> None:
        b = bufs[i]
        impl.texture_surface_into(b["height"], b["depth"], b["normals"], height_scale=scale,
                                  z0=z0_for(scale), edge=edge)

    for i in range(SETS):
        for f in (lab, height, blur, albedo, surface):
            f(i)
    b0 = bufs[0]
    want_l, want_ab = ref.impl.lab(images_host[0], linear=False, lstar_only=False)
    checks["lab_L"] = check("lab L*", b0["lstar"].numpy(), want_l, atol=1e-3)
    checks["lab_ab"] = check("lab a*b*", b0["ab"].numpy(), want_ab, atol=1e-3)
    lstar_host = b0["lstar"].numpy().astype(np.float64)
    checks["height"] = check("height", b0["height"].numpy(),
                             ref.height(lstar_host), atol=1e-6)
    want_blur = ref.blur(lstar_host, sigma, edge)
    checks["blur"] = check("blur", b0["blurred"].numpy(), want_blur, atol=1e-3)
    checks["albedo"] = check("albedo", b0["albedo"].numpy(),
                             ref.albedo(b0["blurred"].numpy().astype(np.float64),
                                        b0["ab"].numpy().astype(np.float64)), atol=1e-5)
    depth_ref, normals_ref = ref.texture_surface(b0["height"].numpy().astype(np.float64),
                                                 scale, edge)
    checks["depth"] = check("depth", b0["depth"].numpy(), depth_ref, atol=1e-5)
    checks["normals"] = check("normals", b0["normals"].numpy(), normals_ref, atol=1e-5)
    for name, f in (("lab", lab), ("height", height), ("blur", blur), ("albedo", albedo),
                    ("texture_surface", surface)):
        record(name, time_graph(dev, f, SETS, args.reps, args.replays))
    # L*a*b* one pixel a thread, from the words that hold the pixel's bytes (this folder)
    variant = "lab_words1"
    b0["lstar"].fill_(float("nan"))
    b0["ab"].fill_(float("nan"))
    launch.lab_words(impl, b0["image"], b0["lstar"], b0["ab"], linear=False)
    checks[f"{variant}_L"] = check(f"{variant} L*", b0["lstar"].numpy(), want_l, atol=1e-3)
    checks[f"{variant}_ab"] = check(f"{variant} a*b*", b0["ab"].numpy(), want_ab, atol=1e-3)
    record(variant, time_graph(dev, lambda i: launch.lab_words(
        impl, bufs[i]["image"], bufs[i]["lstar"], bufs[i]["ab"], linear=False),
        SETS, args.reps, args.replays))
    # the blur with its tap loop at run time (the kernels before fixed tap counts)
    looped = get(args.device, options=WarpOptions(blur_static_taps=0)).impl

    def blur_loop(i: int) -> None:
        b = bufs[i]
        looped.blur_into(b["lstar"], taps, edge, b["rows"], b["blurred"])

    lab(0)
    blur_loop(0)
    checks["blur_runtime_loop"] = check("blur, runtime loop", b0["blurred"].numpy(), want_blur,
                                        atol=1e-3)
    record("blur_runtime_loop", time_graph(dev, blur_loop, SETS, args.reps, args.replays))
    lab(0)

    # -- SSAO ----------------------------------------------------------------------------------
    print(f"SSAO (apron {apron})", flush=True)
    depth_host = b0["depth"].numpy().astype(np.float64)
    normals_host = b0["normals"].numpy().astype(np.float64)
    for method in ("hemisphere", "sao"):
        p = replace(PAPER_PRESET, method=method, blur=0)
        samples = samples_for(p)
        # v3 (the "classes" backend variant): the class-deinterleaved SAO kernel and the
        # two-pixel hemisphere kernel ("fast2"); v4 ("quad"): the tile of bilinear terms;
        # all timed beside the earlier variants
        v3 = "fast2" if method == "hemisphere" else "classes"
        runs = [(v, None) for v in ("plain", "tiled", "fast", v3, "quad")]
        runs += [("quadclass", c) for c in QUADCLASS_CONFIGS]
        for variant, qc in runs:
            name = f"ssao_{method}_{variant}"
            if qc is not None:
                name += f"_{qc[0]}{qc[1]}"
            if not wanted(name):
                continue
            run = ssao_runner(args.device, impl, variant, qc, p, samples, camera, edge, bufs)

            run(0)
            got, want = ssao_windows(ref, depth_host, normals_host, b0["ao"].numpy(), p,
                                     edge, args.window)
            checks[name] = check(name, got, want, atol=1e-3, hard_step=method == "hemisphere")
            record(name, time_graph(dev, run, SETS, args.reps, args.replays), 0.10)
            if variant == "classes" and args.class_configs:
                # occupancy variants: (threads, blocks per SM, unroll)
                for config in CLASS_CONFIGS:
                    tuned = get(args.device, options=WarpOptions(classes_config=config)).impl
                    run = ssao_runner(args.device, tuned, variant, None, p, samples, camera,
                                      edge, bufs)
                    tag = f"{name}_{config[0]}x{config[1]}u{config[2]}"
                    run(0)
                    got, want = ssao_windows(ref, depth_host, normals_host, b0["ao"].numpy(),
                                             p, edge, args.window)
                    checks[tag] = check(tag, got, want, atol=1e-3)
                    record(tag, time_graph(dev, run, SETS, args.reps, args.replays), 0.10)

    def denoise(i: int) -> None:
        impl.denoise_into(bufs[i]["ao"], None, params.blur, bufs[i]["ao_dn"])

    def composite(i: int) -> None:
        b = bufs[i]
        impl.composite_into(b["albedo"], b["ao_dn"], b["normals"], b["depth"], None, camera,
                            phong, b["rgb"])

    for i in range(SETS):
        denoise(i)
        composite(i)
    ao_host = b0["ao"].numpy().astype(np.float64)
    want_dn = ref.impl.denoise(ao_host, None, params.blur)
    checks["denoise"] = check("denoise", b0["ao_dn"].numpy(), want_dn, atol=1e-5)
    checks["composite"] = check("composite", b0["rgb"].numpy(), ref.composite(
        b0["albedo"].numpy().astype(np.float64), b0["ao_dn"].numpy().astype(np.float64),
        normals_host, phong), atol=1e-4)
    record("denoise", time_graph(dev, denoise, SETS, args.reps, args.replays))
    record("composite", time_graph(dev, composite, SETS, args.reps, args.replays))
    # the denoise with its box loops at run time (the kernel before fixed box sizes)
    boxes = get(args.device, options=WarpOptions(denoise_static_size=0)).impl

    def denoise_loop(i: int) -> None:
        boxes.denoise_into(bufs[i]["ao"], None, params.blur, bufs[i]["ao_dn"])

    denoise_loop(0)
    checks["denoise_runtime_loop"] = check("denoise, runtime loops", b0["ao_dn"].numpy(),
                                           want_dn, atol=1e-5)
    record("denoise_runtime_loop", time_graph(dev, denoise_loop, SETS, args.reps,
                                              args.replays))
    denoise(0)

    # -- the whole texture-view frame ---------------------------------------------------------
    print("frame", flush=True)
    hemi = samples_for(params)
    frames = [(v, None) for v in ("plain", "tiled", "fast", "classes", "quad")]
    frames += [("quadclass", c) for c in QUADCLASS_CONFIGS[:3]]
    for variant, qc in frames:
        tag = variant if qc is None else f"{variant}_{qc[0]}{qc[1]}"
        if not wanted(f"frame_{tag}"):
            continue

        ssao_run = ssao_runner(args.device, impl, "quad" if variant == "classes" else variant,
                               qc, params, hemi, camera, edge, bufs)

        def frame(i: int, ssao_run: Callable[[int], None] = ssao_run) -> None:
            lab(i)
            height(i)
            blur(i)
            albedo(i)
            surface(i)
            ssao_run(i)
            denoise(i)
            composite(i)

        record(f"frame_{tag}", time_graph(dev, frame, SETS, args.reps, args.replays), 0.25)
    results["wall_s"] = time.time() - t_start
    results["machine"] = machine(load_start)
    results["all_checks_ok"] = all(c["ok"] for c in checks.values())
    card = "cpu" if not dev.is_cuda else impl.wp_device.name.replace(" ", "_").replace("/", "_")
    if (W, H) != (1920, 1080):
        card += f"_{W}x{H}"
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"warp_{card}.json"
    write_json(path, results)
    print(f"\n{'stage':<30}{'median ms':>12}{'target':>10}")
    for name, t in stages.items():
        target = f"{t['target_ms']:.3f}" if "target_ms" in t else ""
        print(f"{name:<30}{t['median_ms']:>12.4f}{target:>10}")
    print(f"checks ok: {results['all_checks_ok']}  wall {results['wall_s']:.0f} s  -> {path}")
    return 0 if results["all_checks_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())

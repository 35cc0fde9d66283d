"""OpenCL backend figures at Full HD: L* against OpenCV, SSAO-64 against the NumPy backend.

Run on the CPU (PoCL, the default device) or on any OpenCL GPU::

    python benchmarks/bench_opencl.py                      # opencl:pocl
    python benchmarks/bench_opencl.py --device nvidia      # NVIDIA's OpenCL on the GPU machine

In one run it times (medians after warm-up, device arrays unless the row says otherwise):
the L* stage from a uint8 RGB image (device-resident, and host to host with both transfers)
beside OpenCV's ``cv2.cvtColor(img, COLOR_RGB2Lab)`` on the same image, each with its largest
|ΔL*| against colour-science in float64; both SSAO estimators at N = 64 beside the NumPy
backend on the same surface, with the speed-up and the largest |ΔA|; and every other stage.
The result goes to ``benchmarks/results/opencl_<device>.json`` with the machine, the device
and the library versions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from furao import PhongComposite, SSAOParams, backends
from furao.backends.base import z0_for
from furao.bench.common import EDGE, FULL_HD, device_scene, fur_image
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import log, write_json
from furao.bench.table import lstar_reference
from furao.bench.timing import measure
from furao.params import PAPER_PRESET, Camera
from furao.sampling import gaussian_weights, samples_for

RESULTS = Path(__file__).resolve().parent / "results"


def cpu_estimate_ms(fn: Any, sync: Any, threads: int, repeats: int) -> float:
    """Median process CPU time of one call divided by the threads it keeps busy, ms.

    On a machine shared with other work, wall-clock medians grow with the load; this is what
    the call would take alone if its threads stay busy (an estimate, recorded beside the
    wall-clock median, never instead of it).
    """
    fn()
    sync()
    samples = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        sync()
        samples.append((time.process_time() - start) / threads)
    return statistics.median(samples) * 1e3


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.split(":", 1)[-1]).strip("_")


def lstar_rows(backend: Any, image: np.ndarray, ref: np.ndarray, repeats: int,
               warmup: int) -> dict[str, Any]:
    """L* from uint8 RGB: ours (device / host-to-host) and OpenCV's uint8 path, same image."""
    impl = backend.impl
    out: dict[str, Any] = {}
    dev = backend.prepare_image(image)
    t = measure(lambda: impl.lab(dev, linear=False, lstar_only=True), impl=impl,
                repeats=repeats, warmup=warmup)
    mine = backend.lstar(image)
    err = float(np.max(np.abs(mine.astype(np.float64) - ref)))
    cores = os.cpu_count() or 1
    on_device = impl.device_cores
    out["furao_device"] = {**t.as_dict(), "max_abs_dlstar": err,
                           "cpu_estimate_ms": cpu_estimate_ms(
                               lambda: impl.lab(dev, linear=False, lstar_only=True),
                               impl.synchronize, on_device, repeats),
                           "what": "uint8 RGB on the device → L* plane on the device"}
    t = measure(lambda: backend.lstar(image), impl=impl, repeats=repeats, warmup=warmup)
    out["furao_host_to_host"] = {**t.as_dict(), "max_abs_dlstar": err,
                                 "what": "uint8 RGB host array → float32 L* host array "
                                         "(upload, kernel, download)"}
    try:
        import cv2
    except ImportError as exc:
        out["opencv"] = {"skipped": f"not installed ({exc.name}); "
                                    "pip install opencv-python-headless"}
        return out
    t = measure(lambda: cv2.cvtColor(image, cv2.COLOR_RGB2Lab), repeats=repeats, warmup=warmup)
    cv_l = cv2.cvtColor(image, cv2.COLOR_RGB2Lab)[..., 0].astype(np.float64) * 100.0 / 255.0
    out["opencv"] = {**t.as_dict(), "version": cv2.__version__,
                     "threads": cv2.getNumThreads(),
                     "cpu_estimate_ms": cpu_estimate_ms(
                         lambda: cv2.cvtColor(image, cv2.COLOR_RGB2Lab), lambda: None,
                         min(cv2.getNumThreads(), cores), repeats),
                     "max_abs_dlstar": float(np.max(np.abs(cv_l - ref))),
                     "what": "cv2.cvtColor(img, COLOR_RGB2Lab) on uint8 RGB (L as L*·255/100)"}
    base = out["opencv"]["median_ms"]
    for key in ("furao_device", "furao_host_to_host"):
        out[key]["speedup_vs_opencv"] = base / out[key]["median_ms"]
    out["furao_device"]["cpu_estimate_speedup_vs_opencv"] = (
        out["opencv"]["cpu_estimate_ms"] / out["furao_device"]["cpu_estimate_ms"])
    return out


def ssao_rows(backend: Any, reference: Any, image: np.ndarray, samples: int, repeats: int,
              ref_repeats: int) -> dict[str, Any]:
    """Both estimators at ``samples`` on the built-in fur's texture view, ours vs NumPy."""
    out: dict[str, Any] = {}
    for method in ("hemisphere", "sao"):
        # the paper's lengths (R = 12 px, height scale 24 px), as the stage table times them
        params = replace(PAPER_PRESET, method=method, samples=samples, blur=0)
        rows: dict[str, Any] = {"radius_px": float(params.radius),
                                "height_scale_px": float(params.height_scale)}
        results = {}
        for label, b, reps in (("opencl", backend, repeats), ("numpy", reference, ref_repeats)):
            scene = device_scene(b, image, params)
            impl = b.impl
            sset = samples_for(params)

            def run(impl: Any = impl, scene: Any = scene, sset: Any = sset,
                    params: SSAOParams = params) -> Any:
                return impl.ssao(scene.depth, scene.normals, None, Camera.orthographic(),
                                 params, sset, EDGE)

            rows[label] = measure(run, impl=impl, repeats=reps, warmup=1).as_dict()
            threads = getattr(impl, "device_cores", 1)
            rows[label]["cpu_estimate_ms"] = cpu_estimate_ms(run, impl.synchronize, threads,
                                                             reps)
            results[label] = impl.to_numpy(run()).astype(np.float64)
        diff = np.abs(results["opencl"] - results["numpy"])
        rows["speedup_vs_numpy"] = rows["numpy"]["median_ms"] / rows["opencl"]["median_ms"]
        rows["cpu_estimate_speedup_vs_numpy"] = (rows["numpy"]["cpu_estimate_ms"]
                                                 / rows["opencl"]["cpu_estimate_ms"])
        rows["max_abs_da"] = float(diff.max())
        rows["share_within_1e-3"] = float(np.mean(diff <= 1e-3))
        rows["mean_abs_da"] = float(diff.mean())
        out[method] = rows
        log(f"ssao {method}: {rows['opencl']['median_ms']:.1f} ms, NumPy "
            f"{rows['numpy']['median_ms']:.0f} ms, ×{rows['speedup_vs_numpy']:.1f} "
            f"(CPU-time estimate {rows['opencl']['cpu_estimate_ms']:.1f} ms vs "
            f"{rows['numpy']['cpu_estimate_ms']:.0f} ms)")
    return out


def stage_rows(backend: Any, image: np.ndarray, repeats: int, warmup: int) -> dict[str, Any]:
    """Every other stage on device arrays, milliseconds."""
    impl = backend.impl
    params = PAPER_PRESET
    scene = device_scene(backend, image, params)
    dev = scene.image
    lstar, ab = impl.lab(dev, linear=False, lstar_only=False)
    weights = gaussian_weights(2.0)
    blurred = impl.blur(lstar, weights, EDGE)
    albedo = impl.albedo(blurred, ab)
    ao = impl.ssao(scene.depth, scene.normals, None, Camera.orthographic(), params,
                   samples_for(params), EDGE)
    s = params.height_scale
    phong, shiny = PhongComposite(), PhongComposite(ks=0.4)
    cam = Camera.orthographic()
    work = {
        "lab (L*, a*, b*) uint8": lambda: impl.lab(dev, linear=False, lstar_only=False),
        "height": lambda: impl.height(lstar, invert=False, normalize=False),
        "height normalize": lambda: impl.height(lstar, invert=False, normalize=True),
        "blur sigma=2": lambda: impl.blur(lstar, weights, EDGE),
        "albedo": lambda: impl.albedo(blurred, ab),
        "texture_surface": lambda: impl.texture_surface(scene.height, height_scale=s,
                                                        z0=z0_for(s), edge=EDGE),
        "denoise b=4": lambda: impl.denoise(ao, None, 4),
        "composite ks=0": lambda: impl.composite(albedo, ao, scene.normals, scene.depth, None,
                                                 cam, phong),
        "composite ks=0.4": lambda: impl.composite(albedo, ao, scene.normals, scene.depth,
                                                   None, cam, shiny),
    }
    return {name: measure(fn, impl=impl, repeats=repeats, warmup=warmup).as_dict()
            for name, fn in work.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="pocl",
                   help="OpenCL device: 'pocl', a name from `furao backends` or a substring "
                        "of the device name, e.g. 'nvidia' (default: pocl)")
    p.add_argument("--width", type=int, default=FULL_HD[0])
    p.add_argument("--height", type=int, default=FULL_HD[1])
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--numpy-repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=None,
                   help="result file (default: benchmarks/results/opencl_<device>.json)")
    args = p.parse_args(argv)

    load_start = load_average()
    name = args.device if args.device.startswith("opencl") else f"opencl:{args.device}"
    backend = backends.get(name, "float32")
    reference = backends.get("numpy", "float32")
    log(f"{backend!r}")
    image, _ = fur_image(args.width, args.height)
    image = np.ascontiguousarray(image[..., :3])
    ref = lstar_reference(image)
    result: dict[str, Any] = {
        "benchmark": "opencl",
        "backend": {**backend_info(backend), "vector_width": backend.impl.vector_width,
                    "platform_version": backend.impl.platform_version,
                    "fast_math": backend.impl.fast_math},
        "reference_backend": backend_info(reference),
        "size": [args.width, args.height],
        "samples": args.samples,
        "clock": "host (perf_counter around the call, device synchronised)",
    }
    result["lstar"] = lstar_rows(backend, image, ref, args.repeats, 3)
    lst = result["lstar"]
    log("L*: " + ", ".join(f"{k} {v['median_ms']:.2f} ms" for k, v in lst.items()
                           if "median_ms" in v))
    result["ssao"] = ssao_rows(backend, reference, image, args.samples, args.repeats,
                               args.numpy_repeats)
    result["stages"] = stage_rows(backend, image, args.repeats, 3)
    for stage, row in result["stages"].items():
        log(f"{stage}: {row['median_ms']:.2f} ms")
    result["machine"] = machine(load_start)  # the load at the start and at the end
    out = args.out or RESULTS / f"opencl_{_slug(backend.name)}.json"
    write_json(out, result)
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

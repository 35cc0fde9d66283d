"""OpenCL kernel variants on a GPU, beside the Warp CUDA backend in the same run.

Full HD, N = 64, the built-in fur's texture view. For each variant of the OpenCL GPU shape's
uint8 L* / L*a*b* kernel (``lab_groups``: groups of 4 pixels a work-item; outputs from the
buffer pool, and once in new buffers) and of its
orthographic SSAO kernel (``ssao_tile``: "quad2", "quad", "texel", "global"), and for the
Warp CUDA backend's default, in one run:

- checked first, each L* variant on an image of its own: L* against colour-science in float64
  (largest |ΔL*|), a*b* against the NumPy backend in float64, A against the Warp
  CUDA backend's A over the whole frame (SPEC's agreement rule: largest |ΔA|, the share of
  pixels within 1e-3, mean |ΔA|), the kernels that ran named;
- then timed on the device (:func:`furao.bench.timing.measure_stage`, medians): OpenCL as
  the summed kernel events of each call and as the back-to-back time of 10 calls behind a
  held queue (``device_span_ms``), Warp as CUDA-graph replays of 10 calls;
- L* and L*a*b* once more over 8 rotating input images (116 MB, past the L2 cache), so the
  input comes from device memory as in a real frame;
- the fixed cost of each clock: an empty kernel timed by its event and back to back;
- the PTX that NVIDIA's OpenCL compiler made of the L* kernels, written under ``--out``/ptx
  for reading with ptxas and a disassembler.

    python benchmarks/bench_opencl_gpu.py --out DIR [--device nvidia] [--peer warp:cuda:0]

Writes ``opencl_gpu_<device>.json`` into ``--out`` and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import statistics
import sys
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from furao import backends
from furao.bench.common import EDGE, FULL_HD, device_scene, fur_image
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import log, write_json
from furao.bench.table import lstar_reference
from furao.bench.timing import GRAPH_CALLS, measure_stage, queue_span
from furao.params import PAPER_PRESET, Camera
from furao.sampling import samples_for

LAB_GROUPS = (1, 2, 4, 0)
SSAO_TILES = ("auto", "quad2", "quad", "texel", "global")
ROTATING_SETS = 8
"""Input images the rotating L* rows cycle through (14.5 MB of traffic each)."""
EMPTY_SOURCE = """
__kernel void furao_empty(__global float *x) {
    if (get_global_id(0) == 0x7fffffff) x[0] = 0.0f;
}
"""


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.split(":", 1)[-1]).strip("_")


class KernelNames:
    """Records the kernels an OpenCL backend enqueues (which variant really ran)."""

    def __init__(self, impl: Any) -> None:
        self.names: list[str] = []
        real = impl._run

        def run(knl: Any, size: tuple[int, ...], *args: object,
                local: tuple[int, ...] | None = None) -> None:
            self.names.append(knl.function_name)
            real(knl, size, *args, local=local)

        impl._run = run

    def of(self, fn: Callable[[], object]) -> list[str]:
        self.names.clear()
        fn()
        return list(self.names)


def timed(impl: Any, fn: Callable[[], object], repeats: int) -> dict[str, Any]:
    """Call time and device time of ``fn`` (medians, ms)."""
    t, d = measure_stage(fn, impl=impl, repeats=repeats, warmup=3)
    row = {"call_ms": t.median_ms, **d.as_dict()}
    row.pop("device_samples_ms", None)
    return row


def agreement(got: np.ndarray, want: np.ndarray) -> dict[str, float]:
    diff = np.abs(got.astype(np.float64) - want.astype(np.float64))
    return {"max_abs_da": float(diff.max()), "share_within_1e-3": float(np.mean(diff <= 1e-3)),
            "mean_abs_da": float(diff.mean())}


def rotating(call: Callable[[Any], object], inputs: list[Any]) -> Callable[[], object]:
    """``call`` on the next of ``inputs`` at each call (a graph captures each in turn)."""
    cycle = itertools.cycle(inputs)
    return lambda: call(next(cycle))


def with_options(ocl: Any, **changes: Any) -> Any:
    """The OpenCL backend of ``ocl``'s device with its options changed (a backend of its own,
    sharing the device's context, queue and buffer pool)."""
    return backends.get(ocl.name, ocl.precision,
                        options=dataclasses.replace(ocl.impl.options, **changes))


def lstar_rows(ocl: Any, peer: Any, image: np.ndarray, repeats: int) -> dict[str, Any]:
    """L* and L*a*b* from uint8 RGB: each ``lab_groups`` of OpenCL, and Warp's kernel; then
    OpenCL's default and Warp's over rotating inputs."""
    impl, names = ocl.impl, KernelNames(ocl.impl)
    numpy64 = backends.get("numpy", "float64")
    dev = ocl.prepare_image(image)
    pdev = peer.prepare_image(image)
    shifted = [np.ascontiguousarray(np.roll(image, 97 * k, axis=1))
               for k in range(ROTATING_SETS)]
    devs = [ocl.prepare_image(im) for im in shifted]
    pdevs = [peer.prepare_image(im) for im in shifted]
    out: dict[str, Any] = {}
    for lstar_only, label in ((True, "lstar"), (False, "lab")):
        rows: dict[str, Any] = {}
        run = partial(impl.lab, dev, linear=False, lstar_only=lstar_only)
        default_impl, default_names = impl, names
        for k, groups in enumerate(LAB_GROUPS):
            impl = with_options(ocl, lab_groups=groups).impl
            names = KernelNames(impl)
            run = partial(impl.lab, impl.to_device(image), linear=False, lstar_only=lstar_only)
            # each variant checked on an image of its own: a buffer the pool hands back
            # with another variant's output cannot pass
            own = np.ascontiguousarray(np.roll(image, 31 * (k + 1), axis=0))
            lstar, ab = impl.lab(ocl.prepare_image(own), linear=False, lstar_only=lstar_only)
            check = {"max_abs_dlstar": float(np.max(np.abs(
                impl.to_numpy(lstar).astype(np.float64) - lstar_reference(own))))}
            if ab is not None:
                check["max_abs_dab"] = float(np.max(np.abs(
                    impl.to_numpy(ab).astype(np.float64)
                    - numpy64.lab(own, linear=False)[..., 1:])))
            rows[f"groups={groups}"] = {"kernels": names.of(run), **check,
                                        **timed(impl, run, repeats)}
        impl, names = default_impl, default_names
        run = partial(impl.lab, dev, linear=False, lstar_only=lstar_only)
        # outputs in new buffers every call (the backend before its buffer pool)
        pool, impl.allocator = impl.allocator, None
        rows["groups=1 new buffers"] = {"kernels": names.of(run), **timed(impl, run, repeats)}
        impl.allocator = pool
        rows["warp"] = timed(peer.impl, partial(peer.impl.lab, pdev, linear=False,
                                                lstar_only=lstar_only), repeats)
        rows["groups=1 rotating"] = {"sets": ROTATING_SETS, **timed(impl, rotating(
            partial(impl.lab, linear=False, lstar_only=lstar_only), devs), repeats)}
        rows["warp rotating"] = {"sets": ROTATING_SETS, **timed(peer.impl, rotating(
            partial(peer.impl.lab, linear=False, lstar_only=lstar_only), pdevs), repeats)}
        out[label] = rows
    return out


def clock_floor(ocl: Any, repeats: int) -> dict[str, Any]:
    """An empty kernel (one work-group of 256) on each OpenCL clock: what a clock adds."""
    import pyopencl as cl

    impl = ocl.impl
    knl = cl.Kernel(cl.Program(impl.context, EMPTY_SOURCE).build(), "furao_empty")
    buf = impl.to_device(np.zeros(1, np.float32))

    def run() -> None:
        impl._run(knl, (256,), buf.data, local=(256,))

    events = []
    for _ in range(repeats + 3):
        with impl.record_events() as ev:
            run()
        ev[0].wait()
        events.append((ev[0].profile.end - ev[0].profile.start) * 1e-6)
    span = queue_span(run, impl=impl, calls=GRAPH_CALLS, replays=repeats, call_s=2e-5)
    return {"event_ms": statistics.median(events[3:]), "span_ms": span.median_ms,
            **span.extra}


def dump_ptx(ocl: Any, out: Path) -> list[str]:
    """Write the built L* / L*a*b* programs' binaries (PTX on NVIDIA) under ``out``/ptx."""
    import pyopencl as cl

    written: list[str] = []
    folder = out / "ptx"
    folder.mkdir(parents=True, exist_ok=True)
    for (program, options), prg in ocl.impl._state.programs.items():
        if program != "stages" or not any("IN_T=uchar" in o for o in options):
            continue
        tag = "_".join(o[2:].split("=")[0].lower() for o in options
                       if o[2:].split("=")[0] in ("LSTAR_ONLY", "LAB_WHOLE", "GPU_SHAPE"))
        for k, binary in enumerate(prg.get_info(cl.program_info.BINARIES)):
            path = folder / f"stages_{tag or 'plain'}_{k}.ptx"
            path.write_bytes(bytes(binary).rstrip(b"\0"))
            (folder / f"{path.stem}.options").write_text(" ".join(options) + "\n")
            written.append(path.name)
    return written


def ssao_rows(ocl: Any, peer: Any, image: np.ndarray, samples: int,
              repeats: int) -> dict[str, Any]:
    """Both estimators: each ``ssao_tile`` of OpenCL against Warp's default kernel."""
    impl = ocl.impl
    out: dict[str, Any] = {}
    cam = Camera.orthographic()
    for method in ("hemisphere", "sao"):
        # the paper's lengths (R = 12 px, height scale 24 px), as the stage table times them
        params = replace(PAPER_PRESET, method=method, samples=samples, blur=0)
        sset = samples_for(params)
        ps = device_scene(peer, image, params)
        peer_run = partial(peer.impl.ssao, ps.depth, ps.normals, None, cam, params, sset, EDGE)
        want = peer.impl.to_numpy(peer_run())
        rows: dict[str, Any] = {"warp": {"ssao_kernel": peer.impl.explain_ssao(
                                             cam, params, EDGE, False, tuple(ps.depth.shape)),
                                         **timed(peer.impl, peer_run, repeats)}}
        os_ = device_scene(ocl, image, params)
        run = partial(impl.ssao, os_.depth, os_.normals, None, cam, params, sset, EDGE)
        for tile in SSAO_TILES:
            tiled = with_options(ocl, ssao_tile=tile).impl
            run = partial(tiled.ssao, os_.depth, os_.normals, None, cam, params, sset, EDGE)
            rows[tile] = {"kernels": KernelNames(tiled).of(run),
                          **agreement(tiled.to_numpy(run()), want), **timed(tiled, run, repeats)}
        out[method] = rows
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="nvidia", help="OpenCL device substring (default nvidia)")
    p.add_argument("--peer", default="warp:cuda:0", help="the backend compared against")
    p.add_argument("--width", type=int, default=FULL_HD[0])
    p.add_argument("--height", type=int, default=FULL_HD[1])
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)

    name = args.device if args.device.startswith("opencl") else f"opencl:{args.device}"
    load_start = load_average()
    ocl = backends.get(name, "float32")
    peer = backends.get(args.peer, "float32")
    log(f"{ocl!r} beside {peer!r}")
    ocl.impl.synchronize()
    w, h = args.width, args.height
    image = np.ascontiguousarray(fur_image(w, h)[0][..., :3])
    result: dict[str, Any] = {
        "benchmark": "opencl_gpu",
        "backend": backend_info(ocl),
        "peer": backend_info(peer),
        "size": [w, h],
        "samples": args.samples,
        "clock": "device_ms: OpenCL kernel events summed per call, device_span_ms: OpenCL "
                 "back to back behind a held queue; Warp CUDA-graph replays",
    }
    result["clock_floor"] = clock_floor(ocl, args.repeats)
    log(f"empty kernel: event {result['clock_floor']['event_ms']:.4f} ms, back to back "
        f"{result['clock_floor']['span_ms']:.4f} ms")
    result["lab"] = lstar_rows(ocl, peer, image, args.repeats)
    result["ptx"] = dump_ptx(ocl, args.out)
    result["ssao"] = ssao_rows(ocl, peer, image, args.samples, args.repeats)
    for stage, rows in (*result["lab"].items(), *result["ssao"].items()):
        for variant, row in rows.items():
            extra = "".join(f" {k}={row[k]:.3g}" for k in ("max_abs_dlstar", "max_abs_dab",
                                                           "max_abs_da", "share_within_1e-3")
                            if k in row)
            log(f"{stage:10s} {variant:20s} device {row.get('device_ms') or float('nan'):.4f}"
                f" ms, back to back {row.get('device_span_ms') or float('nan'):.4f} ms"
                f"{extra} {','.join(row.get('kernels', []))}")
    out = args.out / f"opencl_gpu_{_slug(ocl.name)}.json"
    result["machine"] = machine(load_start)  # the load at the start and at the end
    write_json(out, result)
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

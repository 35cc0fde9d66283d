"""The Warp horizon class kernel's parts at Full HD: the column-class split (``pad_planes``)
alone, and the tap kernel alone at several CUDA block sizes, beside the whole SSAO call of
the class kernel and of the tiled kernel (shared-memory tiles).

The product launches the class kernels with Warp's default block (256 threads); this study
says what the split costs and whether another block size would pay. Each figure is the median
device ms per launch of a CUDA graph of ``--reps`` launches replayed ``--replays`` times
(:func:`furao.bench.timing.graph_times`); every block size's result is compared with the
default launch's, bit for bit.

    python benchmarks/experiments/horizon_classes_gpu.py --out DIR      (GPU machine)
    python benchmarks/experiments/horizon_classes_gpu.py --device warp:cpu --width 320 \\
        --height 180 --out DIR                                           (a CPU smoke run)

Writes ``horizon_classes_<device>.json`` to --out.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).parents[1]))
from bench_horizon_gpu import EDGE, surface  # noqa: E402

from furao import backends  # noqa: E402
from furao.backends.ssao_setup import class_planes  # noqa: E402
from furao.backends.warp import ssao_horizon as sh  # noqa: E402
from furao.bench.common import FULL_HD, tiled_fur  # noqa: E402
from furao.bench.meta import backend_info, load_average, machine  # noqa: E402
from furao.bench.output import log, write_json  # noqa: E402
from furao.bench.timing import graph_times, measure  # noqa: E402
from furao.params import Camera, SSAOParams  # noqa: E402
from furao.sampling import samples_for  # noqa: E402

BLOCKS = (64, 128, 256, 512, 1024)


def time_ms(fn: Any, impl: Any, reps: int, replays: int) -> float:
    """Median device ms per call (CUDA graph), or host ms per call on the CPU."""
    if not impl.wp_device.is_cuda:
        return measure(fn, impl=impl, repeats=replays, warmup=2, use_events=False).median_ms
    graph = graph_times(fn, impl.wp_device, replays, reps)
    if not graph.samples_s:
        raise RuntimeError(graph.note)
    return graph.median_ms


def study(device: str, impl: Any, image: np.ndarray, params: SSAOParams, reps: int,
          replays: int) -> dict[str, Any]:
    h, w = image.shape[:2]
    cam = Camera.orthographic()
    backend = backends.Backend(impl)
    depth, normals = surface(backend, image, float(params.height_scale))
    samples = samples_for(params)
    lanes = sh.WARP_LANES if impl.is_cuda else 1
    geo = class_planes(cam, params, (h, w), 1, lanes)
    planes = wp.empty(4 * geo.hp * geo.wq, dtype=float, device=impl.wp_device)
    pad = sh.pad_planes_kernel(EDGE == "wrap")
    pad_inputs = [depth, geo.pad, geo.wq, geo.hp, planes]
    tables = sh.class_arrays(impl, samples, cam, params, geo)
    kernel = sh.horizon_classes_kernel(False)
    out = impl._empty((h, w))
    inputs = [planes, geo.wq, geo.hp, geo.pad, geo.blocks, normals, impl.mask_or_dummy(None),
              *tables, samples.count, params.steps, out]
    wp.launch(pad, (geo.hp, 4 * geo.wq), inputs=pad_inputs, device=impl.wp_device)
    wp.launch(kernel, (h, 4 * geo.blocks), inputs=inputs, device=impl.wp_device)
    want = impl.to_numpy(out).copy()

    classes = backends.get(device, "float32", options=backends.WarpOptions(ssao="classes")).impl

    def call() -> None:
        classes.ssao_into(depth, normals, None, cam, params, samples, EDGE, out)

    tiled = backends.get(device, "float32", options=backends.WarpOptions(ssao="tiled")).impl

    def call_tiled() -> None:
        tiled.ssao_into(depth, normals, None, cam, params, samples, EDGE, out)

    row: dict[str, Any] = {
        "planes": [geo.hp, geo.wq, geo.pad, geo.blocks],
        "ssao_call_ms": time_ms(call, impl, reps, replays),
        "tiled_kernel": tiled.explain_ssao(cam, params, EDGE, False, (h, w)),
        "tiled_ssao_call_ms": time_ms(call_tiled, impl, reps, replays),
        "pad_planes_ms": time_ms(lambda: wp.launch(pad, (geo.hp, 4 * geo.wq),
                                                   inputs=pad_inputs, device=impl.wp_device),
                                 impl, reps, replays),
        "taps_ms_by_block": {},
    }
    for block in BLOCKS if impl.is_cuda else (256,):
        def taps(b: int = block) -> None:
            wp.launch(kernel, (h, 4 * geo.blocks), inputs=inputs, device=impl.wp_device,
                      block_dim=b)

        taps()
        same = bool(np.array_equal(impl.to_numpy(out), want))
        row["taps_ms_by_block"][str(block)] = {"ms": time_ms(taps, impl, reps, replays),
                                               "bit_identical": same}
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="warp:cuda:0")
    p.add_argument("--width", type=int, default=FULL_HD[0])
    p.add_argument("--height", type=int, default=FULL_HD[1])
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--replays", type=int, default=30)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    load0 = load_average()
    backend = backends.get(args.device, "float32")
    image = tiled_fur(args.width, args.height)
    default = SSAOParams().in_pixels(args.width, args.height)
    rows = {}
    for label, params in {"horizon S=4 M=8 (default lengths)":
                          replace(default, slices=4, steps=8),
                          "horizon S=2 M=16 (default)": default}.items():
        rows[label] = study(args.device, backend.impl, image, params, args.reps, args.replays)
        log(f"{label}: {rows[label]}")
    result = {"benchmark": "horizon_classes", "machine": machine(load0),
              "size": [args.width, args.height], "backend": backend_info(backend),
              "rows": rows}
    slug = "".join(c if c.isalnum() else "_" for c in result["backend"].get("device", ""))
    log(f"wrote {write_json(args.out / f'horizon_classes_{slug[:60]}.json', result)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

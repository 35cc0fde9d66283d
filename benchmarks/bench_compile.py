"""What compilation costs a user: a new image size on PoCL, a new σ on Warp's CPU.

**PoCL, a new image size.** PoCL builds a work-group function for each kernel and
work-group size it is launched with. Left to choose the group itself, it picks one from the
global size, so every new image size compiled the pipeline's straight-line kernels again.
The backend now launches them in groups one row high and a power of two wide (see
``OpenCLBackend._exact_launch``): at most 9 shapes per kernel, whatever the sizes. For both
launches, ``fixed`` (the product's) and ``pocl`` (PoCL's own choice, the launch before):

- the first and second frame of each size, rendered in this order in one child process with
  PoCL's and pyopencl's on-disk kernel caches off (a machine that never ran the library);
- the steady frame of each size, both launches alternating frame by frame in one process
  (medians after two warm-up rounds), so that the two are compared under the same load.

Each frame is the built-in fur from a fresh HeightMap, so every stage runs.

**Warp CPU, a new σ.** The fixed-count blur passes are compiled for 7, 13, 19 or 25 taps
(``BLUR_TAP_BUCKETS``), shorter passes padded with zero weights. For σ = 1 … 4 at Full HD:
the first call (compilation included, Warp's kernel cache in a fresh folder) and the median
of later calls, beside the runtime-loop pass (``blur_static_taps=0``).

Writes ``compile.json`` to --out.

    PYTHONPATH=src python benchmarks/bench_compile.py --out benchmarks/results
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

SIZES = ["512x512", "451x300", "1000x700", "1024x1024", "1920x1080", "640x480", "1280x720",
         "1366x768", "800x600", "333x777"]
SIGMAS = [1.0, 1.5, 2.0, 2.5, 3.0, 4.0]
LAUNCHES = ("fixed", "pocl")


def _pocl_setup(launch: str) -> Any:
    """The opencl:pocl backend and a function that selects ``launch`` for the next render."""
    import furao
    from furao.backends.opencl.backend import OpenCLBackend

    fixed = OpenCLBackend._exact_launch

    def pocl_choice(self: Any, knl: Any, size: tuple[int, ...],
                    args: tuple[Any, ...]) -> list[Any]:
        return [knl(self.queue, size, None, *args)]

    def select(name: str) -> None:
        OpenCLBackend._exact_launch = fixed if name == "fixed" else pocl_choice  # type: ignore[method-assign]

    select(launch)
    return furao.backends.get("opencl:pocl"), select


@functools.cache
def _image(size: str) -> Any:
    from furao.samples import fur

    w, h = (int(v) for v in size.split("x"))
    return fur(max(w, h), 0).image[:h, :w]


def _frame(be: Any, size: str) -> dict[str, float]:
    """One texture-view frame of the built-in fur at ``size`` from a fresh HeightMap: stage
    times, ms, and the call's wall clock as "call"."""
    import furao

    hm = furao.HeightMap.from_array(_image(size))
    start = time.perf_counter()
    result = furao.render(hm, outputs=("ao", "composite"), backend=be)
    return {**{k: v * 1e3 for k, v in result.timings.items()},
            "call": (time.perf_counter() - start) * 1e3}


def first_calls(launch: str, sizes: list[str]) -> list[dict[str, Any]]:
    """Each size's first frame (compilation included) and its second, in this order."""
    be, _ = _pocl_setup(launch)
    rows = []
    for size in sizes:
        first, second = _frame(be, size), _frame(be, size)
        rows.append({"size": size, "first_ms": first, "second_ms": second["call"]})
        print(f"opencl:pocl {launch:5s} {size:>9s}  first {first['call'] / 1e3:6.2f} s  "
              f"second {second['call']:7.1f} ms", file=sys.stderr, flush=True)
    return rows


def steady(sizes: list[str], repeats: int) -> list[dict[str, Any]]:
    """Both launches in one process, alternating frame by frame (2 warm-up rounds): the
    median of each stage and of the call, ms."""
    be, select = _pocl_setup("fixed")
    rows = []
    for size in sizes:
        frames: dict[str, list[dict[str, float]]] = {name: [] for name in LAUNCHES}
        for i in range(repeats + 2):
            for name in LAUNCHES:
                select(name)
                frame = _frame(be, size)
                if i >= 2:
                    frames[name].append(frame)
        medians = {name: {k: statistics.median(f[k] for f in got) for k in got[0]}
                   for name, got in frames.items()}
        rows.append({"size": size, "repeats": repeats, "median_ms": medians,
                     "call_ratio_fixed_to_pocl": medians["fixed"]["call"]
                     / medians["pocl"]["call"]})
        print(f"opencl:pocl steady {size:>9s}  fixed {medians['fixed']['call']:7.1f} ms  "
              f"pocl {medians['pocl']['call']:7.1f} ms", file=sys.stderr, flush=True)
    return rows


def warp_blur(sigmas: list[float], repeats: int) -> list[dict[str, Any]]:
    import numpy as np

    import furao
    from furao.backends import WarpOptions
    from furao.bench.timing import measure
    from furao.sampling import gaussian_weights

    plane = np.random.default_rng(0).random((1080, 1920)).astype(np.float32)
    rows = []
    for static in (WarpOptions().blur_static_taps, 0):
        be = furao.backends.get("warp:cpu", options=WarpOptions(blur_static_taps=static))
        for sigma in sigmas:
            start = time.perf_counter()
            be.blur(plane, sigma, "wrap")
            first = time.perf_counter() - start
            later = measure(partial(be.blur, plane, sigma, "wrap"), impl=be.impl,
                            repeats=repeats, warmup=1)
            taps = len(gaussian_weights(sigma))
            rows.append({"blur_static_taps": static, "sigma": sigma, "taps": taps,
                         "first_s": first, "steady_ms": later.median_ms})
            print(f"warp:cpu static {static:2d} sigma {sigma:4.2f} ({taps} taps)  first "
                  f"{first:5.2f} s  steady {rows[-1]['steady_ms']:6.1f} ms", file=sys.stderr,
                  flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=SIZES, help="WxH, rendered in this order")
    ap.add_argument("--sigmas", nargs="+", type=float, default=SIGMAS)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--child", choices=(*LAUNCHES, "steady", "warp"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        rows = (warp_blur(args.sigmas, args.repeats) if args.child == "warp"
                else steady(args.sizes, args.repeats) if args.child == "steady"
                else first_calls(args.child, args.sizes))
        json.dump(rows, sys.stdout)
        return 0
    import furao
    from furao.bench.meta import backend_info, load_average, machine
    from furao.bench.output import write_json

    load0 = load_average()
    common = [sys.executable, __file__, "--repeats", str(args.repeats), "--sizes", *args.sizes,
              "--sigmas", *map(str, args.sigmas), "--out", str(args.out), "--child"]

    def run(child: str, env: dict[str, str]) -> Any:
        done = subprocess.run([*common, child], env={**os.environ, **env}, check=True,
                              stdout=subprocess.PIPE, text=True)
        return json.loads(done.stdout)

    no_cache = {"POCL_KERNEL_CACHE": "0", "PYOPENCL_NO_CACHE": "1"}
    first = {launch: run(launch, no_cache) for launch in LAUNCHES}
    steady_rows = run("steady", {})
    with tempfile.TemporaryDirectory() as cache:
        blur = run("warp", {"FURAO_WARP_CACHE": cache})
    write_json(args.out / "compile.json",
               {"benchmark": "compile", "machine": machine(load0),
                "pocl_new_size": {"backend": backend_info(furao.backends.get("opencl:pocl")),
                                  "outputs": ["ao", "composite"], "parameters": "defaults",
                                  "on_disk_caches": "off",
                                  "first_calls": first,
                                  "first_calls_total_s": {k: sum(r["first_ms"]["call"]
                                                                 for r in v) / 1e3
                                                          for k, v in first.items()},
                                  "steady": steady_rows},
                "warp_cpu_blur": {"backend": backend_info(furao.backends.get("warp:cpu")),
                                  "size": [1080, 1920], "edge": "wrap", "rows": blur}})
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

"""Batch throughput: images per second baking a folder serially, in local processes and on a
Dask LocalCluster (see docs/benchmarks.md, "Batch baking").

A folder of ``--count`` distinct ``--size``² images (shifted, flipped and tinted copies of the
built-in fur) is baked with the default preset and every default map (height, AO, albedo,
composite, normal, cavity, panel) on ``--backend`` three ways: serial (one process),
``--jobs 2`` (two spawned processes) and ``--cluster local:2`` (a two-worker LocalCluster on
127.0.0.1). Each mode writes to a fresh folder and is timed once, wall clock, from the call
to the last file written, so worker start-up and each worker's kernel build are included (as
a user sees them). A two-image serial bake first builds the kernels into the backend's disk
cache. Writes ``batch.json``.

    python benchmarks/bench_batch.py --out benchmarks/results [--count 100] [--size 512]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from furao.batch import BakeSettings, find_images, run_batch
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json
from furao.io import write_png
from furao.params import SSAOParams
from furao.samples import fur


def make_library(folder: Path, count: int, size: int) -> list[str]:
    """``count`` distinct uint8 RGB images of ``size``²."""
    base = fur(size, 0).image
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        image = np.roll(base, tuple(rng.integers(0, size, 2)), axis=(0, 1))
        if i % 2:
            image = image[:, ::-1]
        tint = rng.uniform(0.85, 1.0, 3)
        image = np.clip(image.astype(np.float64) * tint, 0, 255).astype(np.uint8)
        write_png(folder / f"fur_{i:03d}.png", image)
    return [str(p) for p in find_images([str(folder)])]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--backend", default="opencl:pocl")
    args = parser.parse_args(argv)
    load_start = load_average()
    settings = BakeSettings(ssao=SSAOParams.preset("default"), backend=args.backend)
    rows: list[dict[str, Any]] = []
    from furao import backends

    payload = {"benchmark": "batch", "config": {"count": args.count, "size": args.size,
                                                "backend": args.backend, "preset": "default",
                                                "maps": list(settings.maps)},
               "backend": backend_info(backends.get(args.backend)), "rows": rows}
    path = Path(args.out) / "batch.json"
    with tempfile.TemporaryDirectory(prefix="furao-batch-") as tmp:
        images = make_library(Path(tmp) / "library", args.count, args.size)
        run_batch(images[:2], settings, Path(tmp) / "warmup", progress=False)
        for mode, options in (("serial", {}), ("jobs 2", {"jobs": 2}),
                              ("LocalCluster 2 workers", {"cluster": "local:2"})):
            start = time.perf_counter()
            report = run_batch(images, settings, Path(tmp) / mode.replace(" ", "_"),
                               progress=False, **options)  # type: ignore[arg-type]
            seconds = time.perf_counter() - start
            if report.failed:
                print(f"{mode}: {len(report.failed)} failed: {report.failed[0].error}",
                      file=sys.stderr)
                return 1
            rows.append({"mode": mode, "images": len(report.done), "seconds": seconds,
                         "images_per_second": len(report.done) / seconds,
                         "task_seconds_median": float(np.median([o.seconds
                                                                 for o in report.done])),
                         "load_after": load_average()})
            print(f"{mode}: {len(report.done)} images in {seconds:.1f} s = "
                  f"{len(report.done) / seconds:.2f} images/s", flush=True)
            payload["machine"] = machine(load_start)
            write_json(path, payload)  # after every mode, so a cut-off run keeps its rows
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

"""The viewer's frame encoding: pictures a second on 1 … ENCODERS threads.

A drag in ``furao view`` is bound by turning each frame into a JPEG once the GPU renders in a
few milliseconds; the server runs up to ``ENCODERS`` encoder threads. This times
:func:`furao.viewer.session.encode_jpeg` (the product: Pillow into an in-memory file, which
it encodes without holding the GIL) beside Pillow into a ``BytesIO`` (which holds it), on the
picture the viewer sends while dragging: the composite of the built-in fur at --size,
converted to uint8 as the viewer does (``to_uint8``). Per thread count: pictures a second
over --seconds of back-to-back work after one warm-up round, and the conversion alone.

Writes ``encode.json`` to --out.

    PYTHONPATH=src python benchmarks/bench_encode.py --size 1920x1080 --out DIR
"""

from __future__ import annotations

import argparse
import io
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

import furao
from furao.bench.meta import load_average, machine
from furao.bench.output import write_json
from furao.viewer.server import ENCODERS
from furao.viewer.session import JPEG_QUALITY, encode_jpeg, to_uint8


def into_bytesio(picture: np.ndarray) -> bytes:
    """Pillow into a BytesIO, as the viewer encoded before."""
    buffer = io.BytesIO()
    Image.fromarray(picture).save(buffer, format="JPEG", quality=JPEG_QUALITY, subsampling=0)
    return buffer.getvalue()


def rate(work: Callable[[], object], threads: int, seconds: float) -> float:
    """Calls of ``work`` a second on ``threads`` threads, each calling it back to back."""
    def loop(deadline: float) -> int:
        n = 0
        while time.perf_counter() < deadline:
            work()
            n += 1
        return n

    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(lambda _: work(), range(threads)))  # warm-up
        start = time.perf_counter()
        done = sum(pool.map(loop, [start + seconds] * threads))
        return done / (time.perf_counter() - start)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", default="1920x1080", help="WxH of the picture [%(default)s]")
    p.add_argument("--seconds", type=float, default=3.0, help="per measurement [%(default)s]")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    load0 = load_average()
    hm = furao.HeightMap.from_sample(min(width, height), 0, edge="wrap")
    tile = furao.render(hm, outputs="composite", backend="numpy")
    reps = (-(-height // tile.composite.shape[0]), -(-width // tile.composite.shape[1]), 1)
    composite = np.tile(tile.composite, reps)[:height, :width].copy()
    result = furao.RenderResult(outputs={"composite": composite}, timings={},
                                plan=tile.plan, backend="numpy")
    picture = to_uint8(result, "composite")
    assert encode_jpeg(picture) == into_bytesio(picture)
    counts = sorted({1, 2, ENCODERS} | ({4} if ENCODERS > 4 else set()))
    rows: list[dict[str, Any]] = []
    for threads in counts:
        row: dict[str, Any] = {"threads": threads}
        for label, work in (("convert", lambda: to_uint8(result, "composite")),
                            ("encode_jpeg", lambda: encode_jpeg(picture)),
                            ("bytesio", lambda: into_bytesio(picture))):
            row[f"{label}_per_s"] = round(rate(work, threads, args.seconds), 2)
        rows.append(row)
        print(f"{threads} thread(s): " + ", ".join(f"{k} {v}" for k, v in row.items()
                                                   if k != "threads"), flush=True)
    write_json(args.out / "encode.json",
               {"benchmark": "encode", "machine": machine(load0), "size": [width, height],
                "jpeg_quality": JPEG_QUALITY, "jpeg_bytes": len(encode_jpeg(picture)),
                "encoders": ENCODERS, "rows": rows, "load_average_end": load_average()})
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

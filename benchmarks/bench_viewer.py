"""Viewer benchmarks: change-to-frame latency and updates per second while dragging the light.

Starts ``furao view`` in its own process (the built-in fur, texture view) and drives it from a
headless client: ``--client browser`` is headless Chromium (Debian's, via Playwright) and
times a change until its frame is drawn on the page's canvas; ``--client ws`` is a Python
WebSocket client and times a change until its frame has arrived and its JPEG is decoded
(for machines without a browser).

latency: one change at a time, alternating two values, after warm-up: a light change (the
composite alone re-runs) and an AO change (radius: SSAO, denoise and composite re-run).
Median, 10th and 90th percentiles, and the server's render and encode medians.

drag: the light moves every 1/60 s (browser: every animation frame) for ``--seconds``; the
client counts the frames it receives per second (the server renders only the newest change,
so this is the rate the viewer keeps up with, never more than the changes sent), and the
latency of each frame's change.

    python benchmarks/bench_viewer.py latency --backend opencl:pocl --size 512
    python benchmarks/bench_viewer.py drag --backend warp:cuda:0 --size 1920x1080 --client ws
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import math
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from furao import backends
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import log, write_json

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def _light(k: int) -> list[float]:
    """The k-th light of a circular drag, view space (toward the viewer)."""
    a = 0.15 * k
    x, y = 0.5 * math.cos(a), 0.5 * math.sin(a)
    return [round(x, 5), round(y, 5), round(-math.sqrt(1 - x * x - y * y), 5)]


def _summary(values: list[float]) -> dict[str, float | int]:
    v = np.asarray(values, dtype=np.float64)
    return {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)),
            "p90": float(np.percentile(v, 90)), "min": float(v.min()), "n": int(v.size)}


def _changes(kind: str, k: int) -> dict[str, Any]:
    return {"light": _light(k)} if kind == "light" else {"radius": 12.0 + 0.5 * (k % 2)}


def _record(samples: dict[str, list[float]], header: dict[str, Any], latency: float) -> None:
    samples["latency_ms"].append(latency)
    samples["render_ms"].append(header["render_ms"])
    samples["encode_ms"].append(header["encode_ms"])
    samples["ran"] = [s["name"] for s in header["stages"] if s["runs"]]  # type: ignore[assignment]
    for stage in header["stages"]:
        if stage["runs"]:
            samples.setdefault(f"stage_{stage['name']}_ms", []).append(stage["ms"])


# -- the Python WebSocket client ---------------------------------------------------------------

def _decode(jpeg: bytes) -> float:
    """Decode a frame's JPEG (as a page would); the time it was done."""
    Image.open(io.BytesIO(jpeg)).load()
    return time.perf_counter()


async def _ws_message(ws: Any) -> tuple[dict[str, Any], bytes]:
    """The next frame's header and JPEG (raises on an error message)."""
    while True:
        message = await ws.recv()
        if isinstance(message, bytes):
            (length,) = struct.unpack(">I", message[:4])
            return json.loads(message[4:4 + length]), message[4 + length:]
        reply = json.loads(message)
        if reply["type"] == "error":
            raise RuntimeError(reply["message"])


async def _ws_frame(ws: Any) -> tuple[dict[str, Any], float]:
    header, jpeg = await _ws_message(ws)
    return header, _decode(jpeg)


async def _ws_latency(url: str, kind: str, warmup: int, repeats: int) -> dict[str, Any]:
    from websockets.asyncio.client import connect

    samples: dict[str, Any] = {"latency_ms": [], "render_ms": [], "encode_ms": []}
    async with connect(url.replace("http", "ws") + "ws", max_size=1 << 26,
                       compression=None) as ws:
        await ws.recv()  # init
        await _ws_frame(ws)
        for k in range(1, warmup + repeats + 1):
            start = time.perf_counter()
            await ws.send(json.dumps({"type": "set", "id": k, "params": _changes(kind, k)}))
            header, end = await _ws_frame(ws)
            if k > warmup:
                _record(samples, header, (end - start) * 1e3)
    return samples


async def _ws_drag(url: str, seconds: float, rate: float) -> dict[str, Any]:
    """Move the light ``rate`` times a second; frames are decoded on 4 threads (as a
    browser decodes off its main thread) so the client never limits the rate."""
    from websockets.asyncio.client import connect

    sent: dict[int, float] = {}
    loop = asyncio.get_running_loop()
    decoders = ThreadPoolExecutor(4)
    decoded: list[asyncio.Future[float]] = []
    headers: list[dict[str, Any]] = []
    async with connect(url.replace("http", "ws") + "ws", max_size=1 << 26,
                       compression=None) as ws:
        await ws.recv()
        await _ws_frame(ws)
        done = asyncio.Event()

        async def drag() -> None:
            k, start = 0, time.perf_counter()
            while True:
                k += 1
                sent[k] = time.perf_counter()
                if k / rate >= seconds:
                    done.set()  # before the last change goes: its frame ends the loop
                await ws.send(json.dumps({"type": "set", "id": k,
                                          "params": {"light": _light(k)}}))
                if done.is_set():
                    return
                await asyncio.sleep(max(0.0, start + k / rate - time.perf_counter()))

        task = asyncio.create_task(drag())
        while not (done.is_set() and headers and max(sent) <= headers[-1]["id"]):
            header, jpeg = await asyncio.wait_for(_ws_message(ws), 120)
            headers.append(header)
            decoded.append(loop.run_in_executor(decoders, _decode, jpeg))
        await task
        ends = await asyncio.gather(*decoded)
    decoders.shutdown()
    span = ends[-1] - ends[0]
    latencies = [(end - sent[h["id"]]) * 1e3 for h, end in zip(headers, ends, strict=True)]
    return {"frames": len(headers), "changes_sent": max(sent), "seconds": span,
            "updates_per_second": (len(headers) - 1) / span if span > 0 else None,
            "latency_ms": _summary(latencies),
            "render_ms": _summary([h["render_ms"] for h in headers]),
            "encode_ms": _summary([h["encode_ms"] for h in headers]),
            "frame_bytes_last": len(jpeg), "dropped": headers[-1]["dropped"],
            "ran": [s["name"] for s in headers[-1]["stages"] if s["runs"]]}


# -- headless Chromium -------------------------------------------------------------------------

_DRAG_JS = """async (seconds) => {
  const v = window.furaoViewer, start = performance.now(), drawn = v.framesDrawn;
  const lat = []; let k = 0, last = null;
  await new Promise((resolve) => {
    const step = () => {
      if (performance.now() - start > seconds * 1000) { resolve(); return; }
      k += 1;
      const x = 0.5 * Math.cos(0.15 * k), y = 0.5 * Math.sin(0.15 * k);
      v.change({ light: [x, y, -Math.sqrt(1 - x * x - y * y)] });
      if (v.lastFrame && v.lastFrame !== last) { last = v.lastFrame; lat.push(last.latency_ms); }
      requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
  });
  return { frames: v.framesDrawn - drawn, changes: k, latencies: lat.filter((x) => x !== null),
           seconds: (performance.now() - start) / 1000 };
}"""


def _browser(url: str, work: Any) -> Any:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, bypass_csp=True,
            args=CHROMIUM_ARGS, viewport={"width": 1600, "height": 1000})
        page = context.new_page()
        page.goto(url)
        page.wait_for_function("window.furaoViewer && furaoViewer.framesDrawn > 0",
                               timeout=120000)
        try:
            return work(page)
        finally:
            context.close()


def _browser_latency(url: str, kind: str, warmup: int, repeats: int) -> dict[str, Any]:
    def work(page: Any) -> dict[str, Any]:
        samples: dict[str, Any] = {"latency_ms": [], "render_ms": [], "encode_ms": []}
        for k in range(1, warmup + repeats + 1):
            header = page.evaluate("(p) => furaoViewer.set(p)", _changes(kind, k))
            if "error" in header:
                raise RuntimeError(header["error"])
            if k > warmup:
                _record(samples, header, header["latency_ms"])
        return samples

    return _browser(url, work)


def _browser_drag(url: str, seconds: float) -> dict[str, Any]:
    def work(page: Any) -> dict[str, Any]:
        out = page.evaluate(_DRAG_JS, seconds)
        return {"frames": out["frames"], "changes_sent": out["changes"],
                "seconds": out["seconds"],
                "updates_per_second": out["frames"] / out["seconds"],
                "latency_ms": _summary(out["latencies"]) if out["latencies"] else None}

    return _browser(url, work)


# -- main -------------------------------------------------------------------------------------

@contextlib.contextmanager
def server_process(argv: list[str]) -> Iterator[str]:
    """``furao view argv`` in its own process (as a user runs it); yields its URL."""
    command = [sys.executable, "-m", "furao.cli", "view", *argv, "--no-browser", "--port", "0"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("serving "):
                yield line.split()[1]
                break
        else:
            raise RuntimeError(f"furao view exited with status {proc.wait()}")
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mode", choices=("latency", "drag"))
    p.add_argument("--backend", default="opencl:pocl")
    p.add_argument("--size", default="512", help="built-in fur side N or WxH [%(default)s]")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--client", choices=("browser", "ws"), default=None,
                   help="[browser for latency, ws for drag]")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=60.0, help="drag changes per second (ws)")
    p.add_argument("--note", default="", help="recorded with the result (e.g. machine load)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = p.parse_args()
    client = args.client or ("browser" if args.mode == "latency" else "ws")
    load_start = load_average()
    with tempfile.TemporaryDirectory() as outdir:
        argv = ["--backend", args.backend, "--size", args.size, "--samples",
                str(args.samples), "-o", outdir]
        be = backends.get(args.backend)
        result: dict[str, Any] = {"mode": args.mode, "client": client, "size": args.size,
                                  "samples": args.samples, "backend": backend_info(be),
                                  "note": args.note}
        with server_process(argv) as url:
            if args.mode == "latency":
                for kind in ("light", "ao"):
                    log(f"{kind} change latency, {args.repeats} repeats, {client} client")
                    raw = _browser_latency(url, kind, args.warmup, args.repeats) \
                        if client == "browser" else \
                        asyncio.run(_ws_latency(url, kind, args.warmup, args.repeats))
                    result[kind] = {k: _summary(v) if k.endswith("_ms") else v
                                    for k, v in raw.items()}
                    log(f"  median {result[kind]['latency_ms']['median']:.1f} ms "
                        f"(render {result[kind]['render_ms']['median']:.1f} ms); "
                        f"ran {', '.join(raw['ran'])}")
            else:
                log(f"dragging the light for {args.seconds:g} s, {client} client")
                result["drag"] = _browser_drag(url, args.seconds) if client == "browser" \
                    else asyncio.run(_ws_drag(url, args.seconds, args.rate))
                log(f"  {result['drag']['updates_per_second']:.1f} updates/s")
    result["machine"] = machine(load_start)
    device = be.name.replace(":", "_")
    path = write_json(args.out / f"viewer_{args.mode}_{device}_{client}.json", result)
    log(f"wrote {path}")
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

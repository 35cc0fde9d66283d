"""What a user's call costs against the device: ``furao.render`` of a texture-view frame
and :func:`furao.scene.render_scene` of a mesh frame.

For each preset (the default horizon, and the paper's hemisphere N = 64 at R = 12 px with
height scale 24) the built-in fur at --size renders once (its texture results are then kept
by the HeightMap), and later calls render the frame (surface, SSAO, composite; outputs "ao"
and "composite" kept on the device, ``to_numpy=False``). The mesh rows do the same through
``render_scene``: the 100k-triangle UV sphere of ``bench_scene.py`` framed at --size, seen
from one camera, its frame being the ray cast, the uv lookups, the displacement, SSAO and
the composite. Per row, with frame replay on (the product) and off (the same backend
without ``frame_capture``):

- ``call_ms``: host wall time of the call (which waits for the device once a call), median
  of --repeats after warm-up;
- ``device_ms``: the frame's device time as the call reports it (the sum of
  ``RenderResult.timings``: CUDA events between stage markers, or around the replayed
  graph), median over the same calls;
- ``call_to_device``: their ratio (the goal: at most 1.3).

Writes ``frame_call_<backend>.json`` to --out.

    PYTHONPATH=src python benchmarks/bench_frame_call.py --backend warp:cuda:0 --out DIR
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import furao
from furao.backends import Backend
from furao.bench.meta import backend_info, load_average, machine
from furao.bench.output import write_json
from furao.samples import fur
from furao.scene import Scene, render_scene, uv_sphere

#: bench_scene.py's 100k-triangle UV sphere: (rings − 1)·2·segments = 100,352 triangles.
SPHERE = {"rings": 225, "segments": 224}

PRESETS = {
    "default (horizon S=2 M=16)": furao.SSAOParams(),
    "paper (hemisphere N=64, R=12 px)": furao.SSAOParams(method="hemisphere", radius=12.0,
                                                         height_scale=24.0),
}


def _without_replay(name: str) -> Backend:
    """A second backend on the same device whose frames never record."""
    impl = type(furao.backends.get(name).impl)(name.split(":", 1)[1])
    impl.frame_capture = lambda: None
    return Backend(impl)


def _render(view: str, hm: furao.HeightMap, scene: Scene, params: furao.SSAOParams,
            be: Backend) -> furao.RenderResult:
    """One frame call of ``view`` ("texture": ``furao.render``; "mesh": ``render_scene``)."""
    if view == "texture":
        return furao.render(hm, params, outputs=("ao", "composite"), backend=be,
                            to_numpy=False)
    return render_scene(hm, scene, params, outputs=("ao", "composite"), backend=be,
                        to_numpy=False)


def _frames(call: Callable[[], furao.RenderResult], repeats: int,
            warmup: int) -> dict[str, Any]:
    calls, device, explain = [], [], ""
    for i in range(warmup + repeats):
        start = time.perf_counter()
        result = call()
        elapsed = (time.perf_counter() - start) * 1e3
        if i >= warmup:
            calls.append(elapsed)
            device.append(sum(result.timings.values()) * 1e3)
            explain = result.plan.explain()
    call, dev = statistics.median(calls), statistics.median(device)
    return {"call_ms": call, "device_ms": dev, "call_to_device": call / dev,
            "replayed": "replayed" in explain, "stages": sorted(result.timings)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="warp:cuda:0")
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--views", default="texture,mesh",
                    help="comma-separated: texture (furao.render), mesh (render_scene)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    load0 = load_average()
    w, h = (int(v) for v in args.size.split("x"))
    image = fur(max(w, h), 0).image[:h, :w]
    backends = {"replay on": furao.backends.get(args.backend)}
    if args.backend.startswith("warp:"):
        backends["replay off"] = _without_replay(args.backend)
    scene = Scene.of(uv_sphere(1.0, **SPHERE), width=w, height=h)
    texture = fur(512, 0).image
    rows = []
    for view in args.views.split(","):
        for preset, params in PRESETS.items():
            for label, be in backends.items():
                hm = furao.HeightMap.from_array(image if view == "texture" else texture)
                call = partial(_render, view, hm, scene, params, be)
                row = {"view": view, "preset": preset, "replay": label,
                       **_frames(call, args.repeats, args.warmup)}
                rows.append(row)
                print(f"{args.backend} {view:7s} {preset:34s} {label:10s} call "
                      f"{row['call_ms']:7.3f} ms  device {row['device_ms']:7.3f} ms  ratio "
                      f"{row['call_to_device']:5.2f}  replayed {row['replayed']}", flush=True)
    slug = args.backend.replace(":", "_")
    write_json(args.out / f"frame_call_{slug}.json",
               {"benchmark": "frame_call", "machine": machine(load0),
                "backend": backend_info(backends["replay on"]), "size": [h, w],
                "mesh": {"triangles": scene.mesh.triangle_count, "texture": [512, 512]},
                "outputs": ["ao", "composite"], "to_numpy": False, "goal": "call <= 1.3 x device",
                "rows": rows})
    return 0


if __name__ == "__main__":
    from furao.bench.output import script_main

    raise SystemExit(script_main(main))

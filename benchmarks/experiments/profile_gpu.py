"""Kernels to read with Nsight Compute: each Warp variant and scene step launched once inside
a profiler range, after its warm-up (compilation and first launch are outside the range).

    ncu --profile-from-start off --clock-control none [--section ... | --set full] \
        python benchmarks/profile_gpu.py [--size 1920x1080] [--no-scene]

(``benchmarks/run_gpu.sh OUT profile`` runs it with the sections it reads.)

It reuses the variant benchmark (checks included) with each timing replaced by a single
profiled launch, then the mesh frame of ``bench_scene.py --gpu`` step by step.
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench_scene

import bench_scene  # noqa: E402
import bench_warp_gpu  # noqa: E402


def profiled(device: Any, launch: Callable[[], None]) -> None:
    """Warm up ``launch``, then run it once between cuProfilerStart and cuProfilerStop
    (on a CPU device: just once more)."""
    launch()
    wp.synchronize_device(device)
    driver = ctypes.CDLL("libcuda.so.1") if device.is_cuda else None
    with wp.ScopedDevice(device):
        if driver is not None:
            driver.cuProfilerStart()
        launch()
        wp.synchronize_device(device)
        if driver is not None:
            driver.cuProfilerStop()


def one_launch(device: Any, launch: Callable[[int], None], sets: int, reps: int,
               replays: int) -> dict[str, float]:
    """Stand-in for ``bench_warp_gpu.time_graph``: profile one launch, report no time."""
    profiled(device, lambda: launch(0))
    return {"median_ms": float("nan"), "single_launch_median_ms": float("nan")}


def scene_steps(size: str, triangles: int, device: str) -> None:
    """Profile one launch of each step of the sphere's mesh frame (hemisphere, N = 64)."""
    import furao
    from furao import SSAOParams, backends
    from furao.scene import parse_size, render_scene

    width, height = parse_size(size)
    be = backends.get(device)
    hm = furao.HeightMap.from_sample(512, 0)
    mesh = bench_scene.sphere_of(triangles)
    scene = bench_scene.scenes(width, height, mesh)["sphere"]
    ssao = SSAOParams(samples=64, method="hemisphere")
    render_scene(hm, scene, ssao, None, ("composite",), be)
    launches = bench_scene.frame_launches(be, hm, scene, scene.world_params(ssao, hm.shape),
                                          scene.phong())
    launches["frame"]()
    profiled(be.impl.wp_device, launches["frame"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--triangles", type=int, default=100_000)
    ap.add_argument("--no-scene", action="store_true")
    ap.add_argument("--no-texture", action="store_true")
    ap.add_argument("--device", default="warp:cuda:0")
    args = ap.parse_args()
    if not args.no_texture:
        bench_warp_gpu.time_graph = one_launch
        sys.argv = [sys.argv[0], "--size", args.size, "--device", args.device,
                    "--out", str(Path(tempfile.gettempdir()) / "furao-profile")]
        bench_warp_gpu.main()
    if not args.no_scene:
        scene_steps(args.size, args.triangles, args.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())

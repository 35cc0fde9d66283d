"""``furao render --model …``: one frame or a turntable of a model, written after computing.

One frame writes ``composite.png``, ``ao.png``, ``normals.png`` and ``panel.png``; a turntable
of N frames writes ``frames/frame_000.png`` … (four digits from 1001 frames on),
``turntable.gif`` and, when imageio-ffmpeg is
installed, ``turntable.mp4``. SSAO lengths given on the command line are in texture pixels
(texels) and are converted to world units with the model's texel size.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .. import __version__, backends
from ..heightmap import HeightMap
from ..io import atomic_path, png_writer, quantize, write_output_set
from ..panel import panel, texture_tile
from ..params import PhongComposite, SSAOParams
from ..pipeline import HostArray, RenderResult, as_display
from ..validation import FuraoError
from .geometry import BUILTIN, Mesh
from .mesh import model
from .view import Scene, frame_seconds, iter_turntable, render_scene

#: Frame size when --size is not given.
DEFAULT_FRAME = (960, 540)
#: Turntable playback rate, frames per second.
FPS = 12
#: Most turntable frames.
MAX_FRAMES = 3600


def have_mp4() -> bool:
    """Whether MP4 writing is available (imageio-ffmpeg is installed)."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def write_gif(path: str | Path, frames: Sequence[np.ndarray], fps: float = FPS) -> Path:
    """An endlessly looping animated GIF of uint8 RGB frames (atomic write)."""
    import imageio.v3 as iio

    target = Path(path)
    with atomic_path(target) as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=".gif", plugin="pillow",
                    duration=round(1000.0 / fps), loop=0)
    return target


def write_mp4(path: str | Path, frames: Sequence[np.ndarray], fps: float = FPS) -> Path:
    """An H.264 MP4 of uint8 RGB frames through imageio-ffmpeg (odd sides padded by one
    pixel: the encoder's 4:2:0 chroma needs even sides)."""
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    hp, wp = h + h % 2, w + w % 2
    target = Path(path)
    with atomic_path(target) as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (wp, hp), fps=fps, macro_block_size=2,
                                             output_params=["-f", "mp4"])
        writer.send(None)
        for f in frames:
            if (hp, wp) != (h, w):
                f = np.pad(f, ((0, hp - h), (0, wp - w), (0, 0)), mode="edge")
            writer.send(np.ascontiguousarray(f[..., :3]))
        writer.close()
    return target


def _progress(total: int) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A progress callback (tqdm when installed, else a counter on stderr) and its closer."""
    try:
        from tqdm import tqdm
    except ImportError:
        def count(k: int, n: int) -> None:
            end = "\n" if k == n else ""
            print(f"\rframe {k}/{n}", end=end, file=sys.stderr, flush=True)

        return count, lambda: None
    bar = tqdm(total=total, unit="frame", desc="turntable", file=sys.stderr)
    return (lambda k, n: bar.update(1)), bar.close


def _frame_size(size: int | tuple[int, int] | None) -> tuple[int, int]:
    if size is None:
        return DEFAULT_FRAME
    if isinstance(size, int):
        return size, size
    return size


def _timings(result: RenderResult[HostArray]) -> str:
    return ", ".join(f"{k} {v * 1e3:.2f}" for k, v in result.timings.items())


def mesh_of(args: argparse.Namespace) -> Mesh:
    """The mesh of --model, with --uv-projection and --crease-angle; either flag where it
    would do nothing (a mesh with its own UVs; a built-in shape, whose normals are exact) is
    an error (a config file's value is left alone: a built-in shape ignores the angle)."""
    from ..cli import flags_given

    if args.model in BUILTIN and flags_given(args, ["crease_angle"]):
        raise FuraoError(f"--crease-angle does not apply to the built-in {args.model}: its "
                         "normals are exact (the angle is for a mesh file's)")
    mesh = model(args.model, uv_fallback=args.uv_projection, crease_angle=args.crease_angle)
    if mesh.uv_mode == "vertex" and flags_given(args, ["uv_projection"]):
        raise FuraoError(f"--uv-projection {args.uv_projection} does not apply: {mesh.name} "
                         "has its own UVs (the projection is for a mesh file without them)")
    return mesh


def render_model(args: argparse.Namespace, hm: HeightMap, ssao: SSAOParams,
                 phong: PhongComposite) -> int:
    """Render ``hm`` on ``args.model`` as the ``render`` command's options say."""
    frames = int(args.turntable or 0)
    if not 0 <= frames <= MAX_FRAMES:
        raise FuraoError(f"--turntable {frames} is out of range: must be 0 .. {MAX_FRAMES}")
    width, height = _frame_size(args.size)
    mesh = mesh_of(args)
    scene = Scene.of(mesh, width=width, height=height, light_view=args.light)
    be = backends.get(args.backend, args.precision)
    out = Path(args.outdir)
    texel = scene.texel_size(hm.shape)  # refuses a mesh without a usable UV area first
    world = scene.world_params(ssao, hm.shape)
    print(f"furao {__version__}: {hm.source} on {scene.mesh.name} "
          f"({scene.mesh.triangle_count} triangles)")
    print(f"backend {be.name}, {width}×{height} px, {args.precision}; texel = {texel:.4g} "
          f"world units: radius {world.radius:.4g}, height scale {world.height_scale:.4g}")
    if frames == 0:
        result = render_scene(hm, scene, ssao, phong, ("ao", "normals", "composite"), be)
        composite = as_display(result, "composite")
        picture = panel([("texture", texture_tile(hm.image, linear=hm.linear)),
                         (f"AO ({ssao.label})", as_display(result, "ao")),
                         ("composite", composite)])
        written = write_output_set(out, {
            "composite.png": png_writer(composite), "ao.png": png_writer(as_display(result, "ao")),
            "normals.png": png_writer(as_display(result, "normals")),
            "panel.png": png_writer(picture)})
        print(f"timings (ms): {_timings(result)}; total {result.total_seconds * 1e3:.1f}")
        print(result.plan.explain())
        print("wrote " + ", ".join(str(p) for p in written))
        return 0
    update, close = (None, lambda: None) if args.no_progress else _progress(frames)
    pictures: list[np.ndarray] = []  # 8-bit frames only: a float result is dropped at once
    shown: list[RenderResult[HostArray]] = []  # the first two frames' plans and timings are printed
    tex_ms: list[float] = []
    frame_ms: list[float] = []
    try:
        for r in iter_turntable(hm, scene, frames, ssao, phong, ("composite",), be,
                                progress=update):
            pictures.append(quantize(as_display(r, "composite"), 8))
            seconds = frame_seconds(r)
            tex_ms.append(seconds["texture"] * 1e3)
            frame_ms.append(seconds["frame"] * 1e3)
            if len(shown) < 2:
                shown.append(r)
    finally:
        close()
    digits = max(3, len(str(frames - 1)))  # names sort in frame order past frame 999
    files: dict[str, Callable[[Path], object]] = {
        f"frames/frame_{k:0{digits}d}.png": png_writer(p) for k, p in enumerate(pictures)}
    files["turntable.gif"] = lambda path: write_gif(path, pictures)
    if have_mp4():
        files["turntable.mp4"] = lambda path: write_mp4(path, pictures)
    # the frames folder is this turntable's: a longer earlier one's extra frames go
    paths = write_output_set(out, files, replaces=("frames/frame_*.png",))
    written = paths[:frames]
    animations = paths[frames:]
    print(f"texture stages: {tex_ms[0]:.2f} ms in frame 1, "
          f"{sum(tex_ms[1:]):.2f} ms in the {frames - 1} other frame(s); "
          f"per frame (surface, SSAO, shading): median {float(np.median(frame_ms)):.2f} ms")
    for k, r in enumerate(shown, 1):
        print(f"frame {k} timings (ms): {_timings(r)}")
        print(f"frame {k} " + r.plan.explain())
    print(f"wrote {len(written)} frames in {out / 'frames'}, "
          + ", ".join(str(p) for p in animations))
    return 0

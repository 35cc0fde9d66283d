"""Command line: ``furao render | backends``.

Errors in the input print one line (``furao: error: …``) and exit with status 2; ``--debug``
shows the traceback instead. The output folder is checked before any computing; the files
are written as one set (:func:`furao.io.write_output_set`) after all computing is done.
SIGTERM ends a run like Ctrl-C (status 143), cleaning up its temporary files.
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from types import FrameType

import numpy as np

from . import __version__, backends
from .heightmap import HeightMap
from .io import check_outdir, png_writer, write_output_set
from .panel import panel
from .params import EDGES, METHODS, PRECISIONS, PhongComposite, SSAOParams
from .pipeline import as_display, render
from .validation import FuraoError


def _vector(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        x, y, z = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None
    return (x, y, z)


def _size(text: str) -> int | tuple[int, int]:
    """--size: N (an int) or WxH."""
    if text.strip().isdigit():
        return int(text)
    from .scene.camera import parse_size

    try:
        return parse_size(text)
    except FuraoError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_render(sub: argparse._SubParsersAction) -> None:
    d_ssao, d_phong = SSAOParams(), PhongComposite()
    p = sub.add_parser("render", help="height, AO, albedo and composite maps of a fur image",
                       description="Render the maps of IMAGE (default: the built-in fur).")
    p.add_argument("image", nargs="?", help="fur photo (PNG/JPEG, 8/16-bit, grey/RGB/RGBA)")
    p.add_argument("-o", "--outdir", default="furao-out", help="output folder [%(default)s]")
    p.add_argument("--backend", help="backend name (see 'furao backends'); default: "
                   "FURAO_BACKEND or the fastest available")
    p.add_argument("--precision", choices=PRECISIONS, default="float32")
    p.add_argument("--size", type=_size, default=None,
                   help="without --model: side N (or WxH) of the built-in fur [512]; with "
                   "--model: the frame, WxH (or N for N×N) [960x540]")
    p.add_argument("--seed", type=int, default=d_ssao.seed,
                   help="seed of the built-in fur and of the SSAO samples [%(default)s]")
    p.add_argument("--max-pixels", type=int, default=None, metavar="N",
                   help="refuse images above N pixels, checked before decoding [8192×8192; "
                   "FURAO_MAX_PIXELS]")
    g = p.add_argument_group("3D scene")
    g.add_argument("--model", help="render on a model: sphere, torus, plane or a mesh file "
                   "(OBJ, PLY, STL, glTF/GLB; no UVs → spherical projection)")
    g.add_argument("--turntable", type=int, default=0, metavar="N",
                   help="with --model: N frames spinning the model once, plus an animated GIF "
                   "(and MP4 when imageio-ffmpeg is installed)")
    g = p.add_argument_group("texture")
    g.add_argument("--sigma", type=float, default=2.0, help="de-shading blur σ, px [%(default)s]")
    g.add_argument("--invert", action="store_true", help="dark fur is high")
    g.add_argument("--normalize", action="store_true", help="min–max stretch the height")
    g.add_argument("--edge", choices=EDGES, default=None,
                   help="border addressing [clamp for photos, wrap for the built-in fur]")
    g = p.add_argument_group("ambient occlusion")
    g.add_argument("--method", choices=METHODS, default=d_ssao.method)
    g.add_argument("--samples", type=int, default=d_ssao.samples)
    g.add_argument("--radius", type=float, default=d_ssao.radius, help="px [%(default)s]")
    g.add_argument("--height-scale", type=float, default=d_ssao.height_scale,
                   help="relief of height 1, px [%(default)s]")
    g.add_argument("--bias", type=float, default=d_ssao.bias)
    g.add_argument("--intensity", type=float, default=d_ssao.intensity, help="sao only")
    g.add_argument("--power", type=float, default=d_ssao.power, help="sao only")
    g.add_argument("--blur", type=int, default=d_ssao.blur, help="AO box denoise, px")
    g = p.add_argument_group("shading")
    g.add_argument("--ka", type=float, default=d_phong.ka)
    g.add_argument("--kd", type=float, default=d_phong.kd)
    g.add_argument("--ks", type=float, default=d_phong.ks)
    g.add_argument("--shininess", type=float, default=d_phong.shininess)
    g.add_argument("--light", type=_vector, default=d_phong.light_dir,
                   help="direction to the light, view space x,y,z (y down, -z toward viewer)")
    p.set_defaults(run=_render)


def _render(args: argparse.Namespace) -> int:
    ssao = SSAOParams(samples=args.samples, radius=args.radius, method=args.method,
                      height_scale=args.height_scale, bias=args.bias, intensity=args.intensity,
                      power=args.power, blur=args.blur, seed=args.seed)
    phong = PhongComposite(ka=args.ka, kd=args.kd, ks=args.ks, shininess=args.shininess,
                           light_dir=args.light)
    if args.model is None and args.turntable:
        raise FuraoError("--turntable needs --model")
    check_outdir(args.outdir)
    if args.image is None:
        side = 512 if args.size is None or args.model is not None else args.size
        hm = HeightMap.from_sample(side, args.seed, blur_sigma=args.sigma,
                                   edge=args.edge or "wrap", max_pixels=args.max_pixels)
        hm = hm.with_options(invert=args.invert, normalize=args.normalize)
    else:
        hm = HeightMap.from_image(args.image, blur_sigma=args.sigma, invert=args.invert,
                                  normalize=args.normalize, edge=args.edge or "clamp",
                                  max_pixels=args.max_pixels)
        if args.size is not None and args.model is None:
            raise FuraoError("--size sets the built-in fur's size (or, with --model, the "
                             "frame); an image is rendered at its own size: resize it first")
    if args.model is not None:
        from .scene.command import render_model

        return render_model(args, hm, ssao, phong)
    result = render(hm, ssao=ssao, phong=phong, backend=args.backend, precision=args.precision,
                    outputs=("height", "albedo", "ao", "composite"), max_pixels=args.max_pixels)
    texture = np.asarray(hm.image)
    texture = texture.astype(np.float64) / (255.0 if texture.dtype == np.uint8 else 65535.0) \
        if texture.dtype.kind == "u" else texture
    picture = panel([("texture", texture[..., :3] if texture.shape[2] >= 3 else texture),
                     ("height (L*)", as_display(result, "height")),
                     (f"AO ({ssao.method}, N={ssao.samples})", as_display(result, "ao")),
                     ("composite", as_display(result, "composite"))])
    maps = {name: as_display(result, name) for name in ("height", "ao", "albedo", "composite")}

    written = write_output_set(args.outdir, {
        "height.png": png_writer(maps["height"], 16), "ao.png": png_writer(maps["ao"]),
        "albedo.png": png_writer(maps["albedo"]),
        "composite.png": png_writer(maps["composite"]), "panel.png": png_writer(picture)})
    h, w = hm.shape
    print(f"furao {__version__}: {hm.source}")
    print(f"backend {result.backend}, {w}×{h} px, {args.precision}")
    print("timings (ms): " + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in result.timings.items())
          + f"; total {result.total_seconds * 1e3:.1f} (a backend's first frame includes "
          "building its kernels; see 'furao bench' for steady-state times)")
    print(result.plan.explain())
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _add_backends(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("backends", help="list every backend, whether it is available, and why")
    p.set_defaults(run=_backends)


def _backends(args: argparse.Namespace) -> int:
    infos = backends.describe()
    width = max(len(i.name) for i in infos)
    for info in infos:
        state = "available" if info.available else "unavailable"
        detail = info.description if info.available else info.reason
        precisions = f" [{', '.join(info.precisions)}]" if info.available else ""
        print(f"{info.name:<{width}}  {state:<11}  {detail}{precisions}")
    try:
        print(f"default: {backends.resolve()}")
    except FuraoError as exc:
        print(f"default: none ({exc})")
    return 0


#: Sub-command installers; each adds its parser and sets ``run``.
COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [_add_render, _add_backends]


def _add_bench(sub: argparse._SubParsersAction) -> None:
    from .bench import add_parser

    add_parser(sub)


COMMANDS.append(_add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="furao", description="Texture-driven fur shading.")
    parser.add_argument("--version", action="version", version=f"furao {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)
    for install in COMMANDS:
        install(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every ``finally`` (temporary files) runs."""


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave SIGTERM as it is
        previous = None
    try:
        return int(args.run(args))
    except (FuraoError, ValueError, OSError, MemoryError) as exc:
        if args.debug:
            traceback.print_exc()
        else:
            text = str(exc) if not isinstance(exc, MemoryError) else \
                "out of memory: lower the image size or ask for fewer outputs"
            print(f"furao: error: {text}", file=sys.stderr)
        return 2
    except Terminated:
        print("furao: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("furao: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

"""Command line: ``furao render | backends | bench``.

Errors in the input print one line (``furao: error: …``) and exit with status 2; ``--debug``
shows the traceback instead. The output folder is checked before any computing; the files
are written as one set (:func:`furao.io.write_output_set`) after all computing is done.
SIGTERM ends a run like Ctrl-C (status 143), cleaning up its temporary files.
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from types import FrameType
from typing import NoReturn

from . import __version__, backends, direction
from .heightmap import HeightMap
from .io import check_file_target, check_outdir, require_writer, user_path
from .params import EDGES, METHODS, PRECISIONS, Length, PhongComposite, SSAOParams
from .validation import FuraoError
from .viewer import add_parser as _add_view


def _vector(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        x, y, z = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None
    return (x, y, z)


def _length(text: str) -> float | Length:
    """--radius / --height-scale: '12px', '12' (pixels) or '2.3%' (of the shorter side)."""
    try:
        return Length.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _size(text: str) -> int | tuple[int, int]:
    """--size: N (an int) or WxH, each side 1 .. 16384."""
    from .scene.camera import MAX_SIDE, parse_size

    if text.strip().isdigit():
        if not 1 <= int(text) <= MAX_SIDE:
            raise argparse.ArgumentTypeError(f"size {text!r} is out of range: must be "
                                             f"1 .. {MAX_SIDE}")
        return int(text)
    try:
        return parse_size(text)
    except FuraoError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_render(sub: argparse._SubParsersAction) -> None:
    d_ssao, d_phong = SSAOParams(), PhongComposite()
    p = sub.add_parser("render", help="height, AO, albedo and composite maps of a fur image",
                       description="Render the maps of IMAGE (default: the built-in fur).")
    p.add_argument("inputs", nargs="*", metavar="IMAGE", type=user_path,
                   help="fur photos (PNG/JPEG, 8/16-bit, grey/RGB/RGBA), folders of them or "
                   "glob patterns; none: the built-in fur")
    p.add_argument("-o", "--outdir", default="furao-out", type=user_path,
                   help="output folder [%(default)s]")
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
    g.add_argument("--model", type=user_path,
                   help="render on a model: sphere, torus, plane or a mesh file (OBJ, PLY, STL, "
                   "glTF/GLB; no UVs → spherical projection)")
    add_mesh_options(g)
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
    g.add_argument("--slices", type=int, default=d_ssao.slices,
                   help="horizon: slices S [%(default)s]")
    g.add_argument("--steps", type=int, default=d_ssao.steps,
                   help="horizon: taps M per side of a slice [%(default)s]")
    g.add_argument("--samples", type=int, default=d_ssao.samples,
                   help="hemisphere / sao: kernel size N [%(default)s]")
    g.add_argument("--radius", type=_length, default=d_ssao.radius,
                   help="'12px' (or 12) or '2.3%%' of the texture's shorter side "
                   "[%(default)s]")
    g.add_argument("--height-scale", type=_length, default=d_ssao.height_scale,
                   help="relief of height 1, '24px' or '9.4%%' [%(default)s]")
    g.add_argument("--bias", type=float, default=d_ssao.bias, help="hemisphere / sao")
    g.add_argument("--intensity", type=float, default=d_ssao.intensity, help="sao only")
    g.add_argument("--power", type=float, default=d_ssao.power, help="sao only")
    g.add_argument("--blur", type=int, default=d_ssao.blur,
                   help="AO box denoise, px (0: off) [%(default)s]")
    g = p.add_argument_group("shading")
    g.add_argument("--ka", type=float, default=d_phong.ka)
    g.add_argument("--kd", type=float, default=d_phong.kd)
    g.add_argument("--ks", type=float, default=d_phong.ks)
    g.add_argument("--shininess", type=float, default=d_phong.shininess)
    g.add_argument("--light", type=_vector, default=d_phong.light_dir,
                   help="direction to the light, view space x,y,z (y down, -z toward viewer)")
    direction.add_arguments(p)
    _add_batch_options(p)
    p.set_defaults(run=_render, reparse=functools.partial(_reparse, p))


def _maps(text: str) -> tuple[str, ...]:
    from .maps import MAP_NAMES

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in MAP_NAMES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown map(s) {', '.join(unknown)}: use "
                                         + ", ".join(MAP_NAMES))
    return names


def _add_batch_options(p: argparse.ArgumentParser) -> None:
    from .batch import FORMATS
    from .maps import CAVITY_SCALE, DEFAULT_MAPS, MAP_NAMES, NORMAL_Y
    from .presets import PRESET_NAMES

    g = p.add_argument_group("maps, batch and config (docs/maps.md)")
    g.add_argument("--outputs", type=_maps, default=DEFAULT_MAPS, metavar="MAP,…",
                   help=f"maps to write, of {','.join(MAP_NAMES)} [{','.join(DEFAULT_MAPS)}]")
    g.add_argument("--name", help="file name template with {stem}, {dir} (the input's "
                   "folder), {map}, {ext} "
                   "[{map}.{ext} for one image, {stem}/{map}.{ext} for a batch]")
    g.add_argument("--format", choices=tuple(FORMATS), default="png",
                   help="png, or 32-bit float exr / tiff [%(default)s]")
    g.add_argument("--bit-depth", type=int, choices=(8, 16), default=None,
                   help="PNG bits per channel [16 for height and normal, and for albedo and "
                   "composite of a 16-bit input; 8 otherwise]")
    g.add_argument("--normal-y", choices=NORMAL_Y, default="opengl",
                   help="normal map green: +Y up (opengl) or down (directx) [%(default)s]")
    g.add_argument("--cavity-scale", type=float, default=CAVITY_SCALE,
                   help="cavity map scale σ, px [%(default)s]")
    g.add_argument("--pack", action="append", metavar="FILE=R:map,G:map,…",
                   help="pack maps into the channels of one file (repeatable), e.g. "
                   "orm.png=R:ao,G:cavity,B:height")
    g.add_argument("--make-tileable", action="store_true",
                   help="blend the photo's borders so it tiles seamlessly (implies wrap)")
    g.add_argument("--jobs", type=int, default=1, help="local worker processes [1]")
    g.add_argument("--cluster", metavar="ADDRESS",
                   help="bake on a Dask scheduler (tcp://host:8786), or local:N worker "
                   "processes")
    g.add_argument("--force", action="store_true",
                   help="in a batch, redo images whose outputs are complete, newer than the "
                   "input and of these settings")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--preset", choices=PRESET_NAMES,
                   help="named AO settings; explicit AO flags override it")
    g.add_argument("--config", metavar="FILE.toml", type=user_path,
                   help="read options from a TOML file; explicit flags override it")
    g.add_argument("--save-config", metavar="FILE.toml", type=user_path,
                   help="write this run's effective options as TOML")


def _render_batch(args: argparse.Namespace, ssao: SSAOParams, phong: PhongComposite) -> int:
    from .batch import (
        BATCH_NAME,
        SINGLE_NAME,
        BakeSettings,
        check_cluster,
        check_jobs,
        find_images,
        is_batch,
        own_outputs,
        run_batch,
    )
    from .maps import parse_pack

    batch = is_batch(args.inputs)
    settings = BakeSettings(
        ssao=ssao, phong=phong, blur_sigma=args.sigma, invert=args.invert,
        normalize=args.normalize, edge=args.edge, make_tileable=args.make_tileable,
        backend=args.backend, precision=args.precision, maps=args.outputs,
        packs=tuple(parse_pack(spec) for spec in args.pack or ()),
        name=args.name or (BATCH_NAME if batch else SINGLE_NAME), format=args.format,
        bits=args.bit_depth, normal_y=args.normal_y, cavity_scale=args.cavity_scale,
        sample_size=512 if args.size is None else args.size, sample_seed=args.seed,
        direction=direction.options_from(args), deshade=args.deshade,
        deshade_height=args.deshade_height, illumination_sigma=args.illumination_sigma)
    found = [str(p) for p in find_images(args.inputs)]
    # a folder or glob that reaches into the output folder: its own outputs are not photos
    own = own_outputs(args.outdir, settings) if batch else set()
    kept = [str(p) for p in find_images(args.inputs, leave_out=own)] if own else found
    sources: list[str | None] = list(kept) if found else [None]  # none: the built-in fur
    check_jobs(args.jobs)
    check_cluster(args.cluster)
    if args.cluster is None:  # this machine bakes: its backend and precision, checked now
        if args.jobs == 1:
            backends.get(args.backend, args.precision)  # made once, and used
        else:
            backends.check(args.backend, args.precision)  # the workers make their own
    report = run_batch(sources, settings, args.outdir, jobs=args.jobs, cluster=args.cluster,
                       force=args.force or not batch,  # one image: always rendered
                       progress=batch and not args.no_progress,
                       catch=batch or args.jobs > 1 or args.cluster is not None)
    taken = set(kept)
    report.left_out = [p for p in found if p not in taken]
    if not batch and report.failed:
        raise FuraoError(report.failed[0].error or "failed")
    _save_config(args)
    if not batch and report.done:
        print(report.done[0].report)
        print("wrote " + ", ".join(report.done[0].files))
        return 0
    print(report.summary())
    return 0 if report.ok else 1


def _reparse(command: argparse.ArgumentParser, parser: argparse.ArgumentParser,
             argv: Sequence[str] | None, args: argparse.Namespace) -> argparse.Namespace:
    from .config import reparse

    args = reparse(parser, command, argv, args)
    args.command_parser = command
    return args


def _crease_angle(text: str) -> float:
    """--crease-angle: degrees, 0 .. 180 (named by its flag, not by the function it feeds)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of degrees") from None
    if not 0.0 <= value <= 180.0:
        raise argparse.ArgumentTypeError(f"{text} is out of range: must be 0 .. 180 degrees")
    return value


def add_mesh_options(group: argparse._ActionsContainer) -> None:
    """--uv-projection and --crease-angle (furao render and furao view)."""
    from .scene.geometry import CREASE_ANGLE
    from .scene.mesh import FALLBACKS

    group.add_argument("--uv-projection", choices=FALLBACKS, default=FALLBACKS[0],
                       help="with --model FILE: the projection a mesh without UVs gets (box "
                       "for flat meshes) [%(default)s]")
    group.add_argument("--crease-angle", type=_crease_angle, default=None, metavar="DEG",
                       help="with --model FILE: compute its normals, ignoring the file's own; "
                       "faces meeting at a sharper angle keep their own normals (180 smooths "
                       "every edge, 0 shades faces flat) [default: the file's normals, or "
                       f"{CREASE_ANGLE:g} where it has none]")


def refuse_mesh_options_without_model(args: argparse.Namespace) -> None:
    """--uv-projection and --crease-angle are a mesh file's: without --model, an error (they
    would do nothing)."""
    if args.model is not None:
        return
    if flags_given(args, ["uv_projection"]):
        raise FuraoError("--uv-projection does not apply without --model: it is the "
                         "projection of a mesh file without UVs")
    if flags_given(args, ["crease_angle"]):
        raise FuraoError("--crease-angle does not apply without --model: it is how a mesh "
                         "file's normals are made")


def refuse_size_with_image(size: object, model: str | None, image: bool) -> None:
    """--size is the built-in fur's side (or a model's frame): with an image, an error."""
    if size is not None and model is None and image:
        raise FuraoError("--size sets the built-in fur's size (or, with --model, the "
                         "frame); an image is rendered at its own size: resize it first")


@functools.cache
def _render_defaults() -> dict[str, object]:
    """Every ``furao render`` option's built-in default (before any config file or preset
    layer, which become the parser's defaults)."""
    return vars(build_parser().parse_args(["render"]))


def flags_given(args: argparse.Namespace, dests: Sequence[str]) -> list[str]:
    """The flags among ``dests`` that the command line set to other than the built-in default
    (an empty list is a None default). A value from ``--config`` or ``--preset`` does not
    count: a config file holds the defaults of runs that make different maps, and a preset's
    fields are the preset's, so that one this run does not read is left alone."""
    defaults = _render_defaults()
    return ["--" + dest.replace("_", "-") for dest in dests
            if not _same(getattr(args, dest), defaults[dest]) and not _layered(args, dest)]


def _same(value: object, other: object) -> bool:
    """Equal as option values: a tuple is its list, NaN is NaN, a None default is []."""
    def plain(v: object) -> object:
        return list(v) if isinstance(v, tuple) else [] if v is None else v

    a, b = plain(value), plain(other)
    nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return nan or a == b


def _layered(args: argparse.Namespace, dest: str) -> bool:
    """Whether option ``dest`` holds the value ``--config`` or ``--preset`` gave it (not a
    flag's): ``args.layered`` is what :func:`furao.config.reparse` layered."""
    layer = getattr(args, "layered", None) or {}
    return dest in layer and _same(getattr(args, dest, None), layer[dest])


def _from_config(args: argparse.Namespace, dest: str) -> bool:
    """Whether option ``dest``'s value is the one ``--config`` gave (not a flag's)."""
    return getattr(args, "config", None) is not None and _layered(args, dest)


#: The map and batch options: a model render writes its frame, or turntable, files only.
MAP_OPTIONS = ("outputs", "name", "format", "bit_depth", "normal_y", "cavity_scale", "pack",
               "jobs", "cluster", "force")


def _do(flags: list[str]) -> str:
    return f"{', '.join(flags)} {'does' if len(flags) == 1 else 'do'}"


#: The fur direction's options: they feed the direction map and Kajiya–Kay highlights only.
DIRECTION_OPTIONS = ("direction_sigma", "direction_derivative_sigma", "rotate", "flow_map",
                     "flow_weight", "comb")


def _uses_direction(args: argparse.Namespace) -> bool:
    """Whether a texture render of ``args`` uses the fur direction: the direction map (named
    or packed), or a Kajiya–Kay highlight (ks > 0) in a composite or panel."""
    wanted = _wanted_maps(args)
    highlight = args.specular == "kajiya-kay" and args.ks > 0.0
    return "direction" in wanted or (highlight and bool(wanted & {"composite", "panel"}))


#: The bake setting (``furao.maps.MAPS_OF_SETTING``) each option sets.
_SETTING_OF_OPTION: dict[str, str] = {
    **dict.fromkeys(("ka", "kd", "ks", "shininess", "light", "specular"), "phong"),
    **dict.fromkeys(("method", "samples", "radius", "bias", "intensity", "power", "blur",
                     "slices", "steps"), "ssao"),
    "height_scale": "ssao.height_scale",
    "sigma": "blur_sigma",
    "normal_y": "normal_y",
    "cavity_scale": "cavity_scale",
}


def _maps_of_option(dest: str, ka: float) -> tuple[str, ...]:
    """The texture-view maps option ``dest`` changes at ambient weight ``ka``; asked for
    none, it would do nothing."""
    from .maps import maps_reading

    return maps_reading(_SETTING_OF_OPTION[dest], ambient=ka > 0.0)


def _wanted_maps(args: argparse.Namespace) -> set[str]:
    """The maps a texture render of ``args`` makes: --outputs and the maps --pack packs."""
    from .maps import parse_pack

    return set(args.outputs) | {m for spec in args.pack or () for m in parse_pack(spec).maps}


def _refuse_options_nothing_reads(args: argparse.Namespace) -> None:
    """An SSAO option the chosen estimator does not read (``params.METHOD_FIELDS``), or, in
    the texture view, an option that changes none of the maps asked for, is an error: the
    output would be the same without it."""
    from .maps import MAP_NAMES
    from .params import METHOD_FIELDS, unread_fields

    reads = METHOD_FIELDS[args.method]
    if given := [d for d in unread_fields(args.method) if flags_given(args, [d])]:
        readers = {d: " or ".join(m for m, fields in METHOD_FIELDS.items() if d in fields)
                   for d in given}
        uses = _clauses(given, readers, "is for --method ", "are for --method ")
        raise FuraoError(f"{_do(flags_given(args, given))} not apply to --method {args.method}, "
                         f"which reads {_and(['--' + f for f in reads])}: {uses}")
    wanted = _wanted_maps(args)
    if args.model is not None or not wanted:  # a model makes every map; no maps: said later
        return
    if given := [d for d in _SETTING_OF_OPTION
                 if not wanted & set(_maps_of_option(d, args.ka)) and flags_given(args, [d])]:
        changes = {d: _maps_phrase([m for m in MAP_NAMES if m in _maps_of_option(d, args.ka)])
                   for d in given}
        made = _and([m for m in MAP_NAMES if m in wanted])
        uses = _clauses(given, changes, "changes only ", "change only ")
        ambient = any(_SETTING_OF_OPTION[d] == "ssao" for d in given) and "composite" in wanted
        raise FuraoError(f"{_do(flags_given(args, given))} not apply here: this render makes "
                         f"{made}, and {uses} ("
                         + ("at --ka 0 the composite has no ambient term; " if ambient else "")
                         + "ask for one of those in --outputs or a --pack)")


def _maps_phrase(maps: Sequence[str]) -> str:
    """"the cavity map", "the composite and panel maps"."""
    return f"the {_and(maps)} map{'s' if len(maps) > 1 else ''}"


def _clauses(dests: Sequence[str], what: dict[str, str], one: str, many: str) -> str:
    """"--a changes only X, --b and --c change only Y" (one: "it changes only X"):
    ``dests`` grouped by ``what``."""
    if len(dests) == 1:
        return f"it {one}{what[dests[0]]}"
    groups: dict[str, list[str]] = {}
    for d in dests:
        groups.setdefault(what[d], []).append("--" + d.replace("_", "-"))
    return ", ".join(f"{_and(flags)} {one if len(flags) == 1 else many}{text}"
                     for text, flags in groups.items())


def _and(items: Sequence[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def _check_before_computing(args: argparse.Namespace) -> None:
    """The output folder, the inputs, --max-pixels (for every reader, worker and render of
    this run) and options that contradict each other, before anything is computed."""
    from .batch import find_images
    from .resources import limit_pixels

    check_outdir(args.outdir)
    if getattr(args, "save_config", None):
        check_file_target(args.save_config, "--save-config")
    limit_pixels(args.max_pixels)
    try:
        images = find_images(args.inputs or ())
    except FuraoError as exc:
        if not _from_config(args, "inputs"):
            raise
        raise FuraoError(f"{args.config}: key 'inputs': {exc} (a config file's paths are "
                         "relative to its folder)") from None
    refuse_size_with_image(args.size, args.model, bool(images))
    if args.model is not None and (given := flags_given(args, MAP_OPTIONS)):
        raise FuraoError(f"{_do(given)} not apply with --model, which writes the frame's "
                         "composite, ao, normals and panel (or the turntable's frames)")
    if args.model is not None and (given := flags_given(args, DIRECTION_OPTIONS)):
        raise FuraoError(f"{_do(given)} not apply with --model: the fur direction feeds the "
                         "direction map and Kajiya–Kay highlights, which need the texture view")
    refuse_mesh_options_without_model(args)
    if args.deshade != "retinex" and (given := flags_given(args, ("illumination_sigma",))):
        raise FuraoError(f"{_do(given)} not apply without --deshade retinex: it is the "
                         "Retinex illumination's σ")
    if args.deshade == "retinex" and (given := flags_given(args, ("sigma",))):
        raise FuraoError(f"{_do(given)} not apply with --deshade retinex: it is the blur "
                         "de-shading's σ (the Retinex illumination's is --illumination-sigma)")
    if args.model is not None and args.specular == "kajiya-kay":
        raise FuraoError("--specular kajiya-kay does not apply with --model: the strand "
                         "highlight follows the fur direction, which needs the texture view")
    if args.specular == "kajiya-kay" and not args.ks > 0.0:
        raise FuraoError("--specular kajiya-kay draws the strand highlight at strength --ks, "
                         f"which is {args.ks:g}: give --ks > 0 (e.g. --ks 0.3)")
    for stroke in args.comb:  # a bad stroke is its own error first
        direction.parse_comb(stroke)
    if args.model is None and not _uses_direction(args) and \
            (given := flags_given(args, DIRECTION_OPTIONS)):
        missing = ("--outputs asks for neither the direction map nor a composite or panel to "
                   "draw the Kajiya–Kay highlight in (add direction or composite)"
                   if args.specular == "kajiya-kay" else
                   "this render makes neither (add --outputs …,direction or --specular "
                   "kajiya-kay --ks 0.3)")
        raise FuraoError(f"{_do(given)} not apply here: the fur direction feeds the direction "
                         f"map and the --specular kajiya-kay highlight, and {missing}")
    _refuse_options_nothing_reads(args)
    if args.cluster is not None and (given := flags_given(args, ["jobs"])):
        raise FuraoError(f"{_do(given)} not apply with --cluster: the cluster's workers bake "
                         "the images (local:N sets their number)")
    if args.make_tileable and args.edge == "clamp":
        raise FuraoError("--make-tileable makes the texture wrap: drop --edge clamp")
    if args.cluster is None:  # this machine writes the maps
        require_writer(args.format)
    if args.bit_depth is not None and args.format != "png":
        raise FuraoError(f"--bit-depth is for PNG maps; --format {args.format} maps are "
                         "32-bit float")
    if args.deshade_height and args.deshade != "retinex":
        raise FuraoError("--deshade-height takes the height from the Retinex de-shaded L*: "
                         "give --deshade retinex")


#: Typed-API fields ("Owner.field") whose option has another name.
_OPTION_OF_FIELD = {"PhongComposite.light_dir": "light", "HeightMap.blur_sigma": "sigma",
                    "DirectionOptions.sigma": "direction_sigma",
                    "DirectionOptions.derivative_sigma": "direction_derivative_sigma",
                    "DirectionOptions.rotation": "rotate"}
#: Errors about one option that name no field or flag, by how they start.
_OPTION_OF_MESSAGE = {"the flow map": "flow_map", "cavity scale = ": "cavity_scale",
                      "bad comb stroke": "comb", "unknown backend": "backend",
                      "mesh file": "model"}


def _option_named(message: str) -> tuple[str, bool] | None:
    """The option (its dest) an error is about, and whether the error refuses its value (by
    its typed-API field, "SSAOParams.radius = …", "jobs = …"; its flag and quoted value,
    "--pack '…': …"; or how it starts) rather than a combination that starts with its flag
    ("--model renders one image: …"); None for others."""
    dest = next((d for prefix, d in _OPTION_OF_MESSAGE.items() if message.startswith(prefix)),
                None)
    if dest is not None:
        return dest, True
    if found := re.match(r"(?:([\w.]+)\.)?(\w+) = ", message):
        return _OPTION_OF_FIELD.get(f"{found.group(1)}.{found.group(2)}", found.group(2)), True
    if found := re.match(r"--([a-z][\w-]*)( ')?", message):
        return found.group(1).replace("-", "_"), found.group(2) is not None
    return None


def _named_by_config(args: argparse.Namespace, exc: Exception) -> Exception:
    """An error about an option whose value came from ``--config``, named like the config's
    other errors: "FILE: bad value for key 'radius': …" for a refused value, "FILE sets key
    'model': …" for a combination it is part of; other errors as they are (:func:`main`
    passes every error of a run through this)."""
    named = _option_named(str(exc))
    if named is None or not _from_config(args, named[0]):
        return exc  # names no option, not in the file, or a flag overrode it
    key = named[0].replace("_", "-")
    if named[1]:
        return FuraoError(f"{args.config}: bad value for key {key!r}: {exc}")
    return FuraoError(f"{args.config} sets key {key!r}: {exc}")


def _render(args: argparse.Namespace) -> int:
    ssao = SSAOParams(samples=args.samples, radius=args.radius, method=args.method,
                      height_scale=args.height_scale, bias=args.bias,
                      intensity=args.intensity, power=args.power, blur=args.blur,
                      seed=args.seed, slices=args.slices, steps=args.steps)
    phong = PhongComposite(ka=args.ka, kd=args.kd, ks=args.ks, shininess=args.shininess,
                           light_dir=args.light, specular=args.specular)
    if args.model is None and flags_given(args, ["turntable"]):
        raise FuraoError("--turntable needs --model")
    _check_before_computing(args)
    if args.model is None:
        return _render_batch(args, ssao, phong)
    from .batch import find_images

    images = find_images(args.inputs or ())  # a glob or folder of one image is that image
    if len(images) > 1:
        raise FuraoError(f"--model renders one image: {len(images)} images given")
    args.image = images[0] if images else None
    if args.image is None:
        side = 512 if args.size is None or args.model is not None else args.size
        hm = HeightMap.from_sample(side, args.seed, blur_sigma=args.sigma,
                                   edge=args.edge or "wrap")
        hm = hm.with_options(invert=args.invert, normalize=args.normalize)
    else:
        hm = HeightMap.from_image(args.image, blur_sigma=args.sigma, invert=args.invert,
                                  normalize=args.normalize, edge=args.edge or "clamp")
    hm = hm.with_options(direction_options=direction.options_from(args),
                         deshade=args.deshade, deshade_height=args.deshade_height,
                         illumination_sigma=args.illumination_sigma)
    if args.make_tileable:
        hm = hm.make_tileable()
    from .scene.command import render_model

    status = render_model(args, hm, ssao, phong)
    _save_config(args)
    return status


def _save_config(args: argparse.Namespace) -> None:
    """--save-config, once the run is done (a refused run writes nothing; the path was
    checked before computing). A batch in which some images failed still saves: its options
    were good."""
    if args.save_config:
        from .config import effective_options, save_config

        save_config(args.save_config, effective_options(args.command_parser, args))


def _add_backends(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("backends", help="list every backend, whether it is available, and why")
    p.set_defaults(run=_backends)


def _backends(args: argparse.Namespace) -> int:
    # the usable ones fastest first (the order "fastest available" takes), then the rest
    infos = sorted(backends.describe(), key=lambda i: (not i.available, i.rank))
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
COMMANDS.append(_add_view)


class Parser(argparse.ArgumentParser):
    """argparse, with a refused option reported in one line (and where to look) instead of
    the whole usage block; the sub-commands' parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


#: A value that starts like a negative number ("-0.3,-0.4,-0.8", "-5px"), which argparse would
#: take for an option unless it is a single plain number.
_NEGATIVE_VALUE = re.compile(r"-\.?[0-9]")


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """``--light -0.35,-0.45,-0.82`` → ``--light=-0.35,-0.45,-0.82``: a long option followed
    by a value that starts like a negative number is joined to it, so that argparse reads the
    value (no option or image of furao starts with a dash and a digit)."""
    tokens = list(argv)
    joined: list[str] = []
    i = 0
    while i < len(tokens):
        token = tokens[i]
        following = tokens[i + 1] if i + 1 < len(tokens) else ""
        if token.startswith("--") and "=" not in token and _NEGATIVE_VALUE.match(following):
            joined.append(f"{token}={following}")
            i += 2
        else:
            joined.append(token)
            i += 1
    return joined


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="furao", description="Texture-driven fur shading.")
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
    argv = attach_negative_values(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave SIGTERM as it is
        previous = None
    try:
        if hasattr(args, "reparse"):  # --config / --preset layers (furao.config)
            args = args.reparse(parser, argv, args)
        return int(args.run(args))
    except (FuraoError, ValueError, OSError, MemoryError) as exc:
        if args.debug:
            traceback.print_exc()
        else:
            text = str(_named_by_config(args, exc)) if not isinstance(exc, MemoryError) else \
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

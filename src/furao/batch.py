"""Batch baking: many images, serial, in local processes, or on a Dask cluster.

One image is one task (:func:`bake_one`): it reads its input, renders the maps the bake asks
for and writes its whole output set through :func:`furao.io.write_output_set`, so a task
never leaves a partial set. A failing image is reported, never raised: the others go on, and
the batch lists every failure at the end. A rerun skips images whose outputs are complete and
newer than their input (:func:`outputs_complete`); ``force`` redoes them.

Runners: serial (``jobs = 1``), ``jobs = N`` local worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`, spawned), or a Dask distributed scheduler
(``cluster = "tcp://host:8786"``, or ``"local:N"`` for a :class:`distributed.LocalCluster` of
N worker processes on 127.0.0.1). Every runner reports progress with a tqdm bar.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import glob
import hashlib
import json
import logging
import multiprocessing
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Generator, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .direction import DirectionOptions
from .heightmap import HeightMap
from .io import (
    StorageFull,
    check_outdir,
    check_set_name,
    is_png_bits,
    map_format,
    recover,
    write_map,
    write_output_set,
)
from .maps import (
    CAVITY_SCALE,
    DEFAULT_BITS,
    DEFAULT_MAPS,
    MAP_NAMES,
    MAP_NEEDS,
    NORMAL_Y,
    Pack,
    file_values,
    make_maps,
    maps_reading,
    pack_channels,
)
from .params import (
    MAX_SIGMA,
    MIN_SIGMA,
    PRECISIONS,
    Edge,
    PhongComposite,
    SSAOParams,
    check_choice,
    check_flag,
    check_sigma,
    unread_fields,
)
from .validation import FuraoError

if TYPE_CHECKING:
    from .pipeline import HostArray, RenderResult

#: File extensions a folder argument or a glob is searched for (what read_image reads).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp", ".webp", ".tga",
                  ".gif", ".ppm", ".pgm", ".pnm")
#: Map file formats and their extension.
FORMATS: dict[str, str] = {"png": "png", "exr": "exr", "tiff": "tif"}
#: Default name template of a batch; a single image writes ``{map}.{ext}`` into the folder.
BATCH_NAME = "{stem}/{map}.{ext}"
SINGLE_NAME = "{map}.{ext}"
#: The built-in fur's stem in file names.
BUILTIN_STEM = "fur"


@dataclass(frozen=True)
class BakeSettings:
    """Everything one image's bake needs besides its input (picklable, sent to workers)."""

    ssao: SSAOParams = field(default_factory=SSAOParams)
    phong: PhongComposite = field(default_factory=PhongComposite)
    blur_sigma: float = 2.0
    invert: bool = False
    normalize: bool = False
    edge: Edge | None = None
    """Border addressing; None: clamp for photos, wrap for the built-in fur."""
    make_tileable: bool = False
    backend: str | None = None
    """None: each worker's FURAO_BACKEND or its fastest backend."""
    precision: str = "float32"
    maps: tuple[str, ...] = DEFAULT_MAPS
    packs: tuple[Pack, ...] = ()
    name: str = BATCH_NAME
    """File name template: {stem} (input name without suffix), {dir} (the name of the folder
    that holds the input), {map}, {ext}."""
    format: str = "png"
    bits: int | None = None
    """PNG bits per channel, 8 or 16; None: 16 for height and normal (and for albedo and
    composite of a 16-bit input), 8 otherwise."""
    normal_y: str = "opengl"
    cavity_scale: float = CAVITY_SCALE
    sample_size: int | tuple[int, int] = 512
    sample_seed: int = 0
    direction: DirectionOptions = field(default_factory=DirectionOptions)
    """Fur direction estimate and edits (the direction map, Kajiya–Kay highlights)."""
    deshade: str = "blur"
    """Albedo de-shading: "blur" or "retinex" (:mod:`furao.deshade`)."""
    deshade_height: bool = False
    illumination_sigma: float = 8.0

    def __post_init__(self) -> None:
        if isinstance(self.maps, str):  # one map, as render(outputs="ao") takes one output
            object.__setattr__(self, "maps", (self.maps,))
        object.__setattr__(self, "maps", tuple(dict.fromkeys(self.maps)))  # each map once
        unknown = [m for m in self.maps if m not in MAP_NAMES]
        if unknown:
            raise FuraoError(f"unknown map(s) {', '.join(map(repr, unknown))} in outputs: "
                             "use " + ", ".join(MAP_NAMES))
        if not self.maps and not self.packs:
            raise FuraoError("no outputs: name at least one map or --pack")
        if self.format not in FORMATS:
            raise FuraoError(f"format {self.format!r} is unknown: use png, exr or tiff")
        if self.bits is not None and not is_png_bits(self.bits):
            raise FuraoError(f"bit depth {self.bits!r} is out of range: must be 8 or 16")
        object.__setattr__(self, "make_tileable",
                           check_flag("BakeSettings", "make_tileable", self.make_tileable))
        if not all(isinstance(p, Pack) for p in self.packs):
            raise FuraoError("BakeSettings.packs must hold furao.maps.Pack (see parse_pack)")
        if self.normal_y not in NORMAL_Y:
            raise FuraoError(f"normal convention {self.normal_y!r} is unknown: use "
                             "opengl or directx")
        try:
            check_sigma("BakeSettings", "cavity_scale", self.cavity_scale, zero=False)
        except FuraoError:  # named as the option is
            raise FuraoError(f"cavity scale = {self.cavity_scale!r} is out of range: must be "
                             f">= {MIN_SIGMA:g} and <= {MAX_SIGMA:g} px") from None
        try:
            self.name.format(stem="x", dir="w", map="y", ext="z")
        except (KeyError, IndexError, ValueError, AttributeError) as exc:
            raise FuraoError(f"--name {self.name!r} is not a valid template ({exc}): use "
                             "{stem}, {dir}, {map} and {ext}") from None
        example = self.name.format(stem="photo", dir="photos", map=(self.maps or ("ao",))[0],
                                   ext=FORMATS[self.format])
        try:  # engines pick a reader by the extension: it must be the format's
            named = map_format(example)
        except FuraoError:
            named = None
        if named != self.format:
            raise FuraoError(f"--name {self.name!r} gives {example!r}, not a "
                             f".{FORMATS[self.format]} name for --format {self.format}: end it "
                             "with .{ext}")
        output_names(self, "{stem}", "{dir}")  # each file's name, and no two the same
        # the texture options, checked by HeightMap itself (on a 1-pixel probe), and the
        # backend's name and precision, so that a bad option fails the batch, not each image
        HeightMap(image=np.zeros((1, 1, 3), np.uint8), blur_sigma=self.blur_sigma,
                  invert=self.invert, normalize=self.normalize, edge=self.edge or "clamp",
                  direction_options=self.direction, deshade=self.deshade,
                  deshade_height=self.deshade_height,
                  illumination_sigma=self.illumination_sigma)
        check_choice("BakeSettings", "precision", self.precision, PRECISIONS)
        if self.backend is not None:
            from . import backends

            backends.resolve(self.backend, self.precision)

    @property
    def render_outputs(self) -> tuple[str, ...]:
        """The :func:`furao.render` outputs the maps and packs need."""
        names = [*self.maps, *(m for p in self.packs for m in p.maps)]
        return tuple(dict.fromkeys(o for n in names for o in MAP_NEEDS[n]))


@dataclass
class BakeOutcome:
    """What one image's task did."""

    source: str | None
    """The input path, or None for the built-in fur."""
    files: list[str] = field(default_factory=list)
    seconds: float = 0.0
    error: str | None = None
    report: str = ""
    """Backend, size, per-stage timings and the plan, for a one-image run."""
    storage_full: bool = False
    """The error was the output storage filling up: every later image would fail too."""


@dataclass
class BatchReport:
    """The outcome of a batch."""

    done: list[BakeOutcome] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[BakeOutcome] = field(default_factory=list)
    seconds: float = 0.0
    not_started: list[str | None] = field(default_factory=list)
    """Images left undone because the batch stopped (the output storage filled up)."""
    left_out: list[str] = field(default_factory=list)
    """Inputs that are this output folder's own outputs (a glob that reaches into it)."""

    @property
    def ok(self) -> bool:
        return not self.failed and not self.not_started

    def summary(self) -> str:
        """Counts, time, and one line per failed image with its error."""
        why = (" (outputs complete, newer than the input and of these settings; --force "
               "redoes them)") if self.skipped else ""
        lines = [f"rendered {len(self.done)}, skipped {len(self.skipped)}{why}, failed "
                 f"{len(self.failed)}; {self.seconds:.1f} s"]
        if self.not_started:
            lines.append(f"  stopped: the output storage is full; {len(self.not_started)} "
                         "image(s) not started (free some space and run again)")
        if self.left_out:
            lines.append(f"  left out {len(self.left_out)} file(s) that this output folder's "
                         "bakes wrote (they matched the inputs)")
        for o in self.failed:
            source = o.source or "the built-in fur"
            named = o.source is not None and o.error is not None and any(
                re.search(rf"(^|\s){re.escape(name)}(:|\s|$)", o.error)
                for name in (o.source, os.path.abspath(o.source)))
            lines.append(f"  failed: {o.error}" if named else f"  failed: {source}: {o.error}")
        return "\n".join(lines)


def _has_magic(pattern: str) -> bool:
    return any(c in pattern for c in "*?[")


def _image_file(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES


def find_images(patterns: Sequence[str | os.PathLike[str]] | str | os.PathLike[str], *,
                leave_out: Iterable[str | os.PathLike[str]] = ()) -> list[Path]:
    """The images named by files, folders (their image files, sorted) and glob patterns
    (the image files they match, sorted), in order, each once; raises naming a missing file
    or a pattern that matches nothing. A file that exists is that file, whatever its name
    (``fur [2].jpg``); one string or path is one pattern. Folder and glob matches among
    ``leave_out`` (e.g. :func:`own_outputs`) are left out; a file named itself never is."""
    if isinstance(patterns, (str, os.PathLike)):
        patterns = [patterns]
    skip = {os.path.abspath(p) for p in leave_out}
    found: list[Path] = []
    for entry in patterns:
        pattern = os.fspath(entry)
        if Path(pattern).is_file():
            found.append(Path(pattern))
        elif Path(pattern).is_dir():  # also a folder named like a pattern ("photos [2]")
            # hidden files (macOS's ._photo.jpg beside photo.jpg) are left out, as globs do
            matches = sorted(p for p in Path(pattern).iterdir()
                             if not p.name.startswith(".") and _image_file(p))
            if not matches:
                inner = any(p.is_dir() and not p.name.startswith(".")
                            for p in Path(pattern).iterdir())
                raise FuraoError(f"no image file ({', '.join(IMAGE_SUFFIXES)}) in folder "
                                 f"{pattern}" + (f" (its sub-folders are not searched: give "
                                                 f"'{Path(pattern) / '**' / '*'}')"
                                                 if inner else ""))
            found.extend(m for m in matches if os.path.abspath(m) not in skip)
        elif _has_magic(pattern):
            matches = [Path(m) for m in sorted(glob.glob(pattern, recursive=True))
                       if _image_file(Path(m))]
            if not matches:
                raise FuraoError(f"no image file matches {pattern!r}")
            found.extend(m for m in matches if os.path.abspath(m) not in skip)
        else:
            raise FuraoError(f"image file not found: {pattern}")
    first: dict[str, Path] = {}  # one file named two ways (photos/a.png, /abs/photos/a.png)
    for path in found:
        first.setdefault(os.path.abspath(path), path)
    return list(first.values())


def is_batch(patterns: Sequence[str | os.PathLike[str]] | str | os.PathLike[str]) -> bool:
    """Whether the arguments name a batch (several, a folder or a glob), not one image (a file
    that exists is one image, whatever its name)."""
    if isinstance(patterns, (str, os.PathLike)):
        patterns = [patterns]
    return len(patterns) > 1 or any(
        not Path(p).is_file() and (_has_magic(os.fspath(p)) or Path(p).is_dir())
        for p in patterns)


def output_names(settings: BakeSettings, stem: str, folder: str = "") -> dict[str, str]:
    """Each map's and pack's file name, relative to the output folder (``folder``: the name
    of the input's folder, {dir}); raises when two of them would be the same file."""
    ext = FORMATS[settings.format]
    names = {m: settings.name.format(stem=stem, dir=folder, map=m, ext=ext)
             for m in settings.maps}
    what = {m: f"map {m}" for m in settings.maps}
    for pack in settings.packs:
        if pack.filename in names:
            raise FuraoError(f"--pack {pack.filename} is given twice: give each pack its own "
                             "file name")
        p = Path(pack.filename)
        try:
            names[pack.filename] = (
                pack.filename.format(stem=stem, dir=folder) if "{" in pack.filename else
                settings.name.format(stem=stem, dir=folder, map=p.stem, ext=p.suffix[1:]))
        except (KeyError, IndexError, ValueError, AttributeError) as exc:
            raise FuraoError(f"--pack {pack.filename!r} is not a valid file name template "
                             f"({type(exc).__name__}: {exc}): a pack's name may hold {{stem}} "
                             "and {dir}"
                             ) from None
        if map_format(names[pack.filename]) != map_format(pack.filename):
            raise FuraoError(f"--pack {pack.filename} would be written as "
                             f"{names[pack.filename]!r} by --name {settings.name!r}: end the "
                             "template with .{ext}, or give the pack its own {stem}")
        what[pack.filename] = f"--pack {pack.filename}"
    owner: dict[str, str] = {}
    for key, rel in names.items():
        check_set_name(rel)
        if rel in owner:
            hint = ("give --name a template with {map}" if key in settings.maps and
                    owner[rel].startswith("map ") else "give them different file names")
            raise FuraoError(f"{owner[rel]} and {what[key]} would both write {rel}: {hint}")
        owner[rel] = what[key]
    return names


def _stem(source: str | None) -> str:
    return BUILTIN_STEM if source is None else Path(source).stem


#: {dir} of the built-in fur, which has no folder.
BUILTIN_DIR = "built-in"


def _folder(source: str | None) -> str:
    """The name of the folder that holds the input ({dir} in a name template)."""
    return BUILTIN_DIR if source is None else Path(os.path.abspath(source)).parent.name


def _fingerprint(value: object) -> str:
    """A stable text of a setting: dataclasses field by field, arrays by their bytes."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        inner = ", ".join(f"{f.name}={_fingerprint(getattr(value, f.name))}"
                          for f in dataclasses.fields(value))
        return f"{type(value).__name__}({inner})"
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value)
        return f"array({data.dtype}, {data.shape}, {hashlib.sha256(data.tobytes()).hexdigest()})"
    if isinstance(value, (tuple, list)):
        return "(" + ", ".join(_fingerprint(v) for v in value) + ")"
    return repr(value)


def _relevant(settings: BakeSettings) -> BakeSettings:
    """``settings`` with what none of its files read set to the default
    (:func:`furao.maps.maps_reading`: the shading without a composite or panel, the
    de-shading σ without an albedo, composite or panel, the SSAO without an AO, composite
    (with an ambient term) or panel and its height scale without those, a normal or a cavity
    map, the normal convention and the cavity scale without their maps; the estimator's
    options that another estimator reads; the fur direction without a direction map or
    strand highlight) and the maps as a set: editing a shared config's shading does not
    rebake an AO-only library, nor does naming the same maps in another order. (It errs
    toward rebaking.)"""
    files = {*settings.maps, *(m for p in settings.packs for m in p.maps)}

    def unread(setting: str) -> bool:
        return not files & set(maps_reading(setting, ambient=settings.phong.needs_ao))

    default = BakeSettings()
    changes: dict[str, object] = {"maps": tuple(sorted(set(settings.maps)))}
    for name in ("phong", "blur_sigma", "normal_y", "cavity_scale"):
        if unread(name):
            changes[name] = getattr(default, name)
    ssao = settings.ssao
    if unread("ssao"):  # the SSAO, but for its relief where that is read
        ssao = dataclasses.replace(default.ssao, height_scale=(
            default.ssao if unread("ssao.height_scale") else ssao).height_scale)
    changes["ssao"] = dataclasses.replace(ssao, **{f: getattr(default.ssao, f)
                                                   for f in unread_fields(ssao.method)})
    outputs = settings.render_outputs
    if "direction" not in outputs and not ("composite" in outputs and settings.phong.strands):
        changes["direction"] = default.direction
    return dataclasses.replace(settings, **changes)  # type: ignore[arg-type]


def settings_digest(settings: BakeSettings) -> str:
    """SHA-256 of what an image's outputs depend on besides the image: furao's version and
    every setting its files read (a flow map, read when the options were made, by its
    pixels); see :func:`_relevant`."""
    from . import __version__

    text = f"furao {__version__}; {_fingerprint(_relevant(settings))}"
    return hashlib.sha256(text.encode()).hexdigest()


def record_name(settings: BakeSettings, stem: str, folder: str = "") -> str:
    """The bake record of image ``stem``, relative to the output folder: a hidden JSON file
    beside its first output that holds :func:`settings_digest`, so that a rerun with other
    settings is not skipped."""
    return _record_beside(output_names(settings, stem, folder), stem)


def _record_beside(names: dict[str, str], stem: str) -> str:
    """:func:`record_name` from the set's file names: beside the first map in the canonical
    order."""
    key = min(names, key=lambda k: (MAP_NAMES.index(k) if k in MAP_NAMES else len(MAP_NAMES), k))
    return (Path(names[key]).parent / f".{stem}.bake.json").as_posix()


def input_stamp(source: str | None) -> dict[str, int | str] | None:
    """The input file's absolute path, size and modification time (ns), as a bake record
    keeps them: an input replaced by other content, even an older file (``cp -p``,
    ``rsync -a``), differs, and so does another folder's photo of the same name, size and
    time."""
    if source is None:
        return None
    try:
        st = os.stat(source)
        path = os.path.abspath(source)
    except OSError:
        return None
    return {"path": path, "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _read_record(path: Path) -> dict[str, object]:
    """A bake record's fields; none where it is missing or unreadable."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _recorded(path: Path, digest: str, stamp: dict[str, int | str] | None) -> bool:
    record = _read_record(path)
    return bool(record.get("settings") == digest and stamp is not None
                and record.get("input") == stamp)


def outputs_complete(source: str | None, targets: Iterable[str | os.PathLike[str]]) -> bool:
    """Whether every target exists and is at least as new as the input (never for the
    built-in fur, which has no input file)."""
    if source is None:
        return False
    try:  # an input or target that cannot be read is not done: its bake reports why
        src = os.stat(source).st_mtime_ns
        return all(os.stat(target).st_mtime_ns >= src for target in targets)
    except OSError:
        return False


def _load(source: str | None, settings: BakeSettings) -> HeightMap:
    if source is None:
        hm = HeightMap.from_sample(settings.sample_size, settings.sample_seed,
                                   edge=settings.edge or "wrap", blur_sigma=settings.blur_sigma)
        hm = hm.with_options(invert=settings.invert, normalize=settings.normalize)
    else:
        hm = HeightMap.from_image(source, invert=settings.invert, normalize=settings.normalize,
                                  edge=settings.edge or "clamp", blur_sigma=settings.blur_sigma)
    hm = hm.with_options(direction_options=settings.direction, deshade=settings.deshade,
                         deshade_height=settings.deshade_height,
                         illumination_sigma=settings.illumination_sigma)
    return hm.make_tileable() if settings.make_tileable else hm


def _bits(settings: BakeSettings, name: str, sixteen_bit_input: bool) -> int:
    if settings.bits is not None:
        return settings.bits
    if sixteen_bit_input and name in ("albedo", "composite"):
        return 16
    return DEFAULT_BITS.get(name, 8)


def _writer(image: np.ndarray, bits: int, fmt: str) -> Callable[[Path], None]:
    def write(tmp: Path) -> None:
        write_map(tmp, image, bits=bits, fmt=fmt)

    return write


def _summary(hm: HeightMap, result: RenderResult[HostArray], settings: BakeSettings) -> str:
    from . import __version__

    h, w = hm.shape
    return "\n".join([
        f"furao {__version__}: {hm.source}",
        f"backend {result.backend}, {w}×{h} px, {settings.precision}",
        "timings (ms): " + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in result.timings.items())
        + f"; total {result.total_seconds * 1e3:.1f} (a backend's first frame includes "
        "building its kernels; see 'furao bench' for steady-state times)",
        result.plan.explain(),
    ])


def bake_one(source: str | None, settings: BakeSettings, outdir: str,
             catch: bool = True) -> BakeOutcome:
    """Render and write one image's output set; with ``catch`` an error is returned in the
    outcome instead of raised."""
    from .pipeline import render

    start = time.perf_counter()
    outcome = BakeOutcome(source=source)
    try:
        stamp = input_stamp(source)  # before reading: a change while baking redoes it
        hm = _load(source, settings)
        result = render(hm, ssao=settings.ssao, phong=settings.phong, backend=settings.backend,
                        precision=settings.precision, outputs=settings.render_outputs)
        wanted = tuple(dict.fromkeys([*settings.maps,
                                      *(m for p in settings.packs for m in p.maps)]))
        height_scale = float(settings.ssao.in_pixels(hm.shape[1], hm.shape[0]).height_scale)
        maps = make_maps(result, wanted, image=hm.image, height_scale=height_scale,
                         edge=hm.edge, normal_y=settings.normal_y,
                         cavity_scale=settings.cavity_scale,
                         ao_label=f"AO ({settings.ssao.label})", linear=hm.linear)
        deep = hm.image.dtype == np.uint16
        names = output_names(settings, _stem(source), _folder(source))
        files = {names[m]: _writer(file_values(m, maps[m], settings.format),
                                   _bits(settings, m, deep), settings.format)
                 for m in settings.maps}
        for pack in settings.packs:
            bits = settings.bits or max(_bits(settings, m, deep) for m in pack.maps)
            fmt = map_format(pack.filename)
            values = {m: file_values(m, maps[m], fmt) for m in pack.maps}
            files[names[pack.filename]] = _writer(pack_channels(pack, values), bits, fmt)
        record = _record_beside(names, _stem(source))
        listed = set(names.values()) | _listed(Path(outdir) / record)  # a narrower rerun's too
        files[record] = _text_writer(json.dumps({"furao": "bake record",
                                                 "settings": settings_digest(settings),
                                                 "input": stamp,
                                                 "outputs": sorted(listed)}))
        written = write_output_set(outdir, files)
        outcome.files = [str(p) for p in written  # the maps, not the record
                         if p.name != Path(record).name]
        outcome.report = _summary(hm, result, settings)
    except Exception as exc:  # noqa: BLE001 - one image's failure is data for the batch
        if not catch:
            raise
        outcome.error = str(exc) or type(exc).__name__
        outcome.storage_full = isinstance(exc, StorageFull)
        if not isinstance(exc, (FuraoError, ValueError, OSError)):
            outcome.error = f"{type(exc).__name__}: {outcome.error}"
    outcome.seconds = time.perf_counter() - start
    return outcome


def _text_writer(text: str) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.write_text(text, encoding="utf-8")
    return write


def plan_batch(sources: Sequence[str | None], settings: BakeSettings, outdir: str,
               force: bool = False) -> tuple[list[str | None], list[str]]:
    """(to render, skipped as done); raises when two images would write the same file. An
    image is done when its every output exists, is at least as new as the image, and its
    bake record holds these settings' digest."""
    owner: dict[str, str | None] = {}
    todo: list[str | None] = []
    skipped: list[str] = []
    digest = settings_digest(settings)
    for source in sources:
        targets = []
        names = output_names(settings, _stem(source), _folder(source))
        for rel in names.values():
            if rel in owner:
                hint = ("give --name a template that tells them apart, e.g. "
                        "'{dir}_{stem}/{map}.{ext}' ({dir}: the input's folder)"
                        if "{dir}" not in settings.name else
                        "give --name a template that tells them apart")
                raise FuraoError(f"{owner[rel] or 'the built-in fur'} and "
                                 f"{source or 'the built-in fur'} would both write {rel}: "
                                 + hint)
            owner[rel] = source
            targets.append(Path(outdir) / rel)
        record = Path(outdir) / _record_beside(names, _stem(source))
        if (not force and source is not None and outputs_complete(source, targets)
                and _recorded(record, digest, input_stamp(source))):
            skipped.append(source)
        else:
            todo.append(source)
    return todo, skipped


#: What a runner yields: each image's outcome as its task ends (closing it cancels the rest).
Outcomes = Generator[BakeOutcome, None, None]
Runner = Callable[[list[str | None], BakeSettings, str], Outcomes]


def _serial(todo: list[str | None], settings: BakeSettings, outdir: str,
            catch: bool = True) -> Outcomes:
    for source in todo:
        yield bake_one(source, settings, outdir, catch)


class WorkerTerminated(BaseException):
    """SIGTERM in a local worker process, raised past ``bake_one``'s error handling so that
    every ``finally`` removes the half-written set; then the worker exits."""


def _raise_terminated(signum: int, frame: object) -> None:
    if not _BAKING:  # between images: nothing to clean up
        os._exit(128 + signal.SIGTERM)
    raise WorkerTerminated


#: Whether this worker is baking an image (SIGTERM then cleans up before it exits).
_BAKING: list[bool] = []


#: Set by the parent when the batch stops: a worker takes no new image after it.
_STOP: list[object] = []
#: The outcome of an image a worker did not start because the batch had stopped.
NOT_STARTED = "not started: the batch was stopped"


def _worker_init(stop: object) -> None:
    """A local worker's start. Ctrl-C in a terminal reaches the whole process group: the
    parent stops the batch and sets ``stop``, and a worker finishes the image it is on but
    starts no other (the pool hands each worker its next image ahead of time). SIGTERM
    raises :class:`WorkerTerminated`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _raise_terminated)
    _STOP[:] = [stop]


def _bake_in_worker(source: str | None, settings: BakeSettings, outdir: str) -> BakeOutcome:
    if _STOP and _STOP[0].is_set():  # type: ignore[attr-defined]
        return BakeOutcome(source=source, error=NOT_STARTED)
    _BAKING.append(True)
    try:
        return bake_one(source, settings, outdir)
    except WorkerTerminated:  # its temporary files are gone by now
        os._exit(128 + signal.SIGTERM)
    finally:
        _BAKING.clear()


def _processes(jobs: int) -> Runner:
    def run(todo: list[str | None], settings: BakeSettings,
            outdir: str) -> Outcomes:
        context = multiprocessing.get_context("spawn")
        stop = context.Event()
        pool = concurrent.futures.ProcessPoolExecutor(jobs, mp_context=context,
                                                      initializer=_worker_init,
                                                      initargs=(stop,))
        try:
            futures = {pool.submit(_bake_in_worker, s, settings, outdir): s for s in todo}
            for future in concurrent.futures.as_completed(futures):
                yield _collect(futures[future], future.result)
        except BaseException:  # Ctrl-C, SIGTERM, or the batch stopping: start nothing more
            stop.set()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)

    return run


def _collect(source: str | None, result: Callable[[], BakeOutcome]) -> BakeOutcome:
    """A task's outcome, or a failed one when the task itself died (a lost worker)."""
    try:
        return result()
    except concurrent.futures.process.BrokenProcessPool:
        return BakeOutcome(source=source, error=LOST_WORKER)
    except Exception as exc:  # noqa: BLE001 - a lost task fails alone
        return BakeOutcome(source=source, error=f"task failed: {type(exc).__name__}: {exc}")


#: A local worker process ended before its task did.
LOST_WORKER = ("task failed: a worker process ended abruptly (killed, out of memory, or, in a "
               "script, run_batch(jobs=N) called outside `if __name__ == \"__main__\":`, which "
               "every worker then runs again)")


def _dask(address: str) -> Runner:
    def run(todo: list[str | None], settings: BakeSettings,
            outdir: str) -> Outcomes:
        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise FuraoError("--cluster needs dask.distributed: pip install 'furao[cluster]'") \
                from None
        if address.startswith("local:"):
            count = address.partition(":")[2]
            cluster = LocalCluster(n_workers=int(count), threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   preload=[__name__])  # dask_setup, below
            client = Client(cluster)
        else:
            cluster = None
            try:
                client = Client(address, timeout="30s")
            except (OSError, ValueError) as exc:
                raise FuraoError(f"--cluster {address}: cannot reach a Dask scheduler there "
                                 f"({exc}); give tcp://HOST:PORT or local:N") from None
        try:
            # workers elsewhere need absolute paths (on storage they share with the client)
            futures = {client.submit(bake_one, None if s is None else str(Path(s).absolute()),
                                     settings, outdir, pure=False,
                                     key=f"furao-bake-{i}-{_stem(s)}"): s
                       for i, s in enumerate(todo)}
            for future in as_completed(futures):
                outcome = _collect(futures[future], future.result)
                outcome.source = futures[future]
                yield outcome
        except BaseException:  # Ctrl-C: the tasks cancelled as the cluster closes are ours
            logging.getLogger("distributed").setLevel(logging.ERROR)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    return run


def dask_setup(worker: object) -> None:
    """Dask's preload hook, run in each worker of the ``local:N`` cluster furao starts: the
    terminal's Ctrl-C reaches the workers too, and the batch stops from the client (which
    cancels the tasks), so a worker ignores it; furao reports the tasks' failures itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.ERROR)


def check_cluster(address: object) -> str | None:
    """A cluster address: None, "local:N" (N >= 1) or a scheduler's address."""
    if address is None:
        return None
    if not isinstance(address, str) or not address:
        raise FuraoError(f"cluster = {address!r}: give a scheduler address "
                         "(tcp://HOST:PORT) or local:N")
    if address.startswith("local:"):
        count = address.partition(":")[2]
        if not count.isdigit() or int(count) < 1:
            raise FuraoError(f"--cluster {address!r}: expected local:N with N >= 1")
    return address


def check_jobs(jobs: object) -> int:
    """The number of local worker processes: an integer >= 1."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise FuraoError(f"jobs = {jobs!r} is out of range: must be an integer >= 1")
    return jobs


def run_batch(sources: Sequence[str | os.PathLike[str] | None], settings: BakeSettings,
              outdir: str | os.PathLike[str], *, jobs: int = 1, cluster: str | None = None,
              force: bool = False, progress: bool = True, catch: bool = True) -> BatchReport:
    """Bake every source (a path, or None for the built-in fur) into ``outdir``.

    ``jobs`` local processes, or ``cluster`` (a scheduler address or "local:N"); ``catch =
    False`` (serial only) lets the first error propagate, as a one-image run does.
    """
    from tqdm import tqdm

    check_jobs(jobs)
    check_cluster(cluster)
    if not isinstance(settings, BakeSettings):
        raise FuraoError(f"settings must be furao.batch.BakeSettings, got "
                         f"{type(settings).__name__}")
    paths = [None if s is None else os.fspath(s) for s in sources]
    out = str(check_outdir(outdir).absolute())
    recover(out)  # a killed run's half-moved set is finished before deciding what is done
    todo, skipped = plan_batch(paths, settings, out, force)
    report = BatchReport(skipped=skipped)
    start = time.perf_counter()
    if cluster is not None:
        runner: Runner = _dask(cluster)
    elif jobs > 1 and len(todo) > 1:
        runner = _processes(min(jobs, len(todo)))
    else:
        def runner(t: list[str | None], s: BakeSettings, o: str) -> Outcomes:
            return _serial(t, s, o, catch)
    bar = tqdm(total=len(todo), unit="image", disable=not progress or not todo,
               file=sys.stderr, dynamic_ncols=True)
    outcomes = runner(todo, settings, out)
    with bar, contextlib.closing(outcomes):  # an interrupt cancels what has not started
        for outcome in outcomes:
            (report.failed if outcome.error else report.done).append(outcome)
            bar.set_postfix(failed=len(report.failed), refresh=False)
            bar.update()
            if outcome.storage_full:  # every later image would fail the same way
                break
    report.seconds = time.perf_counter() - start
    order = {s: i for i, s in enumerate(todo)}
    report.done.sort(key=lambda o: order[o.source])
    report.failed.sort(key=lambda o: order[o.source])
    if any(o.storage_full for o in report.failed):
        ended = {o.source for o in (*report.done, *report.failed)}
        report.not_started = [s for s in todo if s not in ended]
    return report


def _listed(record: Path) -> set[str]:
    """The files a bake record lists (none for a record of an earlier release)."""
    listed = _read_record(record).get("outputs", [])
    return {rel for rel in listed if isinstance(rel, str)} if isinstance(listed, list) else set()


def own_outputs(outdir: str | os.PathLike[str], settings: BakeSettings | None = None
                ) -> set[str]:
    """The absolute paths of the files this output folder's bakes wrote, by their records:
    leave them out of the inputs (:func:`find_images`), so that ``lib/**/*.png`` with ``-o
    lib/baked`` does not bake its maps as photos. A record of an earlier release lists no
    files: for it, the names ``settings`` would give its image are taken ({dir} is newer)."""
    root = Path(outdir)
    if not root.is_dir():
        return set()
    own: set[str] = set()
    for record in root.rglob(".*.bake.json"):
        listed = _listed(record)
        if not listed and settings is not None:
            stem = record.name[1:-len(".bake.json")]
            with contextlib.suppress(FuraoError):
                listed = set(output_names(settings, stem).values())  # no {dir} back then
        own.update(os.path.abspath(root / rel) for rel in listed)
    return own

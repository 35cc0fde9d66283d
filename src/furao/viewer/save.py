"""Save maps and presets from the viewer, into the one folder given with ``-o``.

Maps are the files ``furao render`` writes (texture view: height.png (16-bit), ao.png,
albedo.png, composite.png, panel.png; on a model: composite.png, ao.png, normals.png,
panel.png), each computed first and then written atomically. A preset is the equivalent
``furao render`` command line, which reproduces the composite.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import write_bytes, write_png
from ..panel import panel
from ..pipeline import as_display
from .session import LiveSession, texture_picture
from .settings import Settings

#: The preset's file name in the output folder.
PRESET_NAME = "preset.sh"


@dataclass(frozen=True)
class Source:
    """What the viewer was started on, as ``furao render`` options (never from the page)."""

    image: str | None
    """Absolute path of the texture, or None for the built-in fur."""
    seed: int
    size: str | None
    """--size as given (fur side or model frame), or None."""
    model: str | None
    backend: str
    precision: str


def write_output_set(outdir: Path, files: Mapping[str, Callable[[Path], None]]) -> list[Path]:
    """Write each ``name: writer`` into ``outdir`` (every writer writes atomically)."""
    written = []
    for name, writer in files.items():
        target = outdir / name
        writer(target)
        written.append(target)
    return written


def _png(image: np.ndarray, bits: int = 8) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        write_png(path, image, bits=bits)

    return write


def save_maps(session: LiveSession, settings: Settings, outdir: Path) -> list[Path]:
    """Render the maps of ``settings`` (kept stages are reused) and write them."""
    s = settings
    method = f"AO ({s.ssao.method}, N={s.ssao.samples})"
    if session.model is None:
        result, hm = session.result(s, ("height", "albedo", "ao", "composite"))
        height, ao = as_display(result, "height"), as_display(result, "ao")
        composite = as_display(result, "composite")
        picture = panel([("texture", texture_picture(hm)), ("height (L*)", height),
                         (method, ao), ("composite", composite)])
        files = {"height.png": _png(height, 16), "ao.png": _png(ao),
                 "albedo.png": _png(as_display(result, "albedo")),
                 "composite.png": _png(composite), "panel.png": _png(picture)}
    else:
        result, hm = session.result(s, ("ao", "normals", "composite"))
        composite, ao = as_display(result, "composite"), as_display(result, "ao")
        picture = panel([("texture", texture_picture(hm)), (method, ao),
                         ("composite", composite)])
        files = {"composite.png": _png(composite), "ao.png": _png(ao),
                 "normals.png": _png(as_display(result, "normals")),
                 "panel.png": _png(picture)}
    return write_output_set(outdir, files)


def render_command(source: Source, settings: Settings, outdir: Path) -> list[str]:
    """The ``furao render`` arguments that reproduce ``settings``' composite."""
    s, a, p = settings, settings.ssao, settings.phong
    args = ["furao", "render"] + ([source.image] if source.image else [])
    if source.model:
        args += ["--model", source.model]
    if source.size:
        args += ["--size", source.size]
    args += ["--seed", str(source.seed), "--backend", source.backend,
             "--precision", source.precision, "--sigma", repr(s.sigma), "--edge", s.edge]
    args += ["--invert"] if s.invert else []
    args += ["--normalize"] if s.normalize else []
    args += ["--method", a.method, "--samples", str(a.samples), "--radius", repr(a.radius),
             "--height-scale", repr(a.height_scale), "--bias", repr(a.bias),
             "--intensity", repr(a.intensity), "--power", repr(a.power), "--blur", str(a.blur),
             "--ka", repr(p.ka), "--kd", repr(p.kd), "--ks", repr(p.ks),
             "--shininess", repr(p.shininess), "--light", ",".join(map(repr, p.light_dir)),
             "-o", str(outdir)]
    return args


def save_preset(source: Source, settings: Settings, outdir: Path,
                default_pitch: float = 0.0) -> Path:
    """Write the equivalent ``furao render`` command line as ``outdir/preset.sh``."""
    lines = ["#!/bin/sh", "# furao view preset: this command renders the same composite"]
    if source.model and (settings.yaw, settings.pitch, settings.zoom) != \
            (0.0, default_pitch, 1.0):
        lines.append(f"# camera orbit yaw {settings.yaw:g}°, pitch {settings.pitch:g}°, zoom "
                     f"{settings.zoom:g}: furao render shows the model's default view")
    lines.append(shlex.join(render_command(source, settings, outdir)))
    return write_bytes(outdir / PRESET_NAME, ("\n".join(lines) + "\n").encode())

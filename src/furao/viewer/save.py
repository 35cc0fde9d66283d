"""Save maps and presets from the viewer, into the one folder given with ``-o``.

Maps are the files ``furao render`` writes for the same settings (texture view: the batch
baker's single-image set, :func:`furao.batch.bake_one`; on a model: composite.png, ao.png,
normals.png, panel.png), each written atomically by :func:`furao.io.write_output_set`. A
preset is a ``furao render --config`` file (TOML, :mod:`furao.config`) of the same settings,
which reproduces the same maps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..io import write_output_set, write_png
from ..panel import panel, texture_tile
from ..params import unread_fields
from ..pipeline import as_display
from ..validation import FuraoError
from .session import LiveSession
from .settings import Settings

#: The preset's file name in the output folder (``furao render --config preset.toml``).
PRESET_NAME = "preset.toml"


@dataclass(frozen=True)
class Source:
    """What the viewer was started on, as ``furao render`` options (never from the page)."""

    image: str | None
    """Path of the texture as given (relative to the working folder), or None for the
    built-in fur."""
    outdir: str
    """The ``-o`` folder as given."""
    seed: int
    size: str | None
    """--size as given (fur side or model frame), or None."""
    model: str | None
    backend: str
    precision: str
    uv_projection: str | None = None
    """--uv-projection for a mesh file without UVs (None: the default)."""
    crease_angle: float | None = None
    """--crease-angle of a mesh file's normals (None: the default)."""


def _png(image: np.ndarray, bits: int = 8) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        write_png(path, image, bits=bits)

    return write


def save_maps(session: LiveSession, settings: Settings, source: Source,
              outdir: Path) -> list[Path]:
    """Write the maps ``furao render`` writes for ``settings``."""
    s = settings
    if session.model is None:
        from ..batch import SINGLE_NAME, BakeSettings, bake_one

        bake = BakeSettings(ssao=s.ssao, phong=s.phong, blur_sigma=s.sigma, invert=s.invert,
                            normalize=s.normalize, edge=s.edge, backend=session.backend.name,
                            precision=session.backend.precision, name=SINGLE_NAME,
                            sample_size=session.base.shape[::-1] if source.image is None
                            else 512, sample_seed=source.seed)
        outcome = bake_one(source.image, bake, str(outdir), catch=False)
        return [Path(f) for f in outcome.files]
    result, hm = session.result(s, ("ao", "normals", "composite"))
    composite, ao = as_display(result, "composite"), as_display(result, "ao")
    picture = panel([("texture", texture_tile(hm.image, linear=hm.linear)),
                     (f"AO ({s.ssao.label})", ao),
                     ("composite", composite)])
    files = {"composite.png": _png(composite), "ao.png": _png(ao),
             "normals.png": _png(as_display(result, "normals")), "panel.png": _png(picture)}
    return write_output_set(outdir, files)


def render_command(source: Source, settings: Settings) -> list[str]:
    """The ``furao render`` arguments that reproduce ``settings``' composite (paths as the
    viewer was given them)."""
    s, a, p = settings, settings.ssao, settings.phong
    options: dict[str, object] = {
        "model": source.model, "uv-projection": source.uv_projection,
        "crease-angle": source.crease_angle,
        "size": source.size, "seed": source.seed,
        "backend": source.backend, "precision": source.precision, "sigma": s.sigma,
        "edge": s.edge, "method": a.method, "slices": a.slices, "steps": a.steps,
        "samples": a.samples, "radius": a.radius, "height-scale": a.height_scale,
        "bias": a.bias, "intensity": a.intensity, "power": a.power, "blur": a.blur,
        "ka": p.ka, "kd": p.kd, "ks": p.ks, "shininess": p.shininess,
        # at ks = 0 no highlight is drawn, whichever model (the CLI refuses Kajiya–Kay there)
        "specular": p.specular if p.ks > 0.0 else None,
        "light": ",".join(map(str, p.light_dir)), "outdir": source.outdir}
    for name in unread_fields(a.method):  # only the estimator's own (the CLI refuses others)
        options[name] = None
    args = ["furao", "render"]
    # --name=value: a value that starts with a minus (the default light) stays a value
    args += [f"--{name}={value}" for name, value in options.items() if value is not None]
    args += ["--invert"] if s.invert else []
    args += ["--normalize"] if s.normalize else []
    return args + (["--", source.image] if source.image else [])  # "-fur.png" is an image


def save_preset(source: Source, settings: Settings, outdir: Path) -> Path:
    """Write ``outdir/preset.toml``: ``furao render --config`` it to render the same maps
    (a model at its default view: ``furao render`` has no camera options)."""
    from ..cli import build_parser
    from ..config import effective_options, save_config

    argv = render_command(source, settings)[1:]
    parser = build_parser()
    try:
        args: Any = parser.parse_args(argv)
        args = args.reparse(parser, argv, args)
    except SystemExit:  # argparse refused the command line: a bug here, not the user's
        raise FuraoError(f"cannot save the preset: 'furao render' refused "
                         f"{' '.join(argv)}") from None
    return save_config(outdir / PRESET_NAME, effective_options(args.command_parser, args))

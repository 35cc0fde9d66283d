"""Named AO settings: ``draft``, ``default`` and ``quality`` (estimator, samples, denoise).

The table is data: :data:`PRESETS` maps a name to the :class:`~furao.SSAOParams` fields it
sets (every other field keeps its default). ``SSAOParams.preset(name)`` and ``furao render
--preset NAME`` read it. Each preset's error against the ray-marched reference AO and its
time come from ``furao bench error`` (benchmarks/results/error.json);
``python -m furao.presets [error.json] [--backend NAME] [--doc docs/maps.md]`` prints
them as the table in docs/maps.md (or rewrites it there).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .validation import FuraoError


@dataclass(frozen=True)
class Preset:
    """A named set of SSAOParams fields and what it is for."""

    name: str
    purpose: str
    fields: Mapping[str, Any]


PRESETS: Mapping[str, Preset] = MappingProxyType({
    "draft": Preset("draft", "fast previews: horizon, 2 slices × 8 steps a side (32 taps)",
                    MappingProxyType({"method": "horizon", "slices": 2, "steps": 8,
                                      "blur": 0})),
    "default": Preset("default", "the library's defaults: horizon, 2 slices × 16 steps a side "
                      "(64 taps), no denoise",
                      MappingProxyType({"method": "horizon", "slices": 2, "steps": 16,
                                        "blur": 0})),
    "quality": Preset("quality", "final bakes: horizon, 4 slices × 16 steps a side (128 taps)",
                      MappingProxyType({"method": "horizon", "slices": 4, "steps": 16,
                                        "blur": 0})),
})
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def preset_fields(name: str) -> dict[str, Any]:
    """The SSAOParams fields preset ``name`` sets; raises for an unknown name."""
    if name not in PRESETS:
        raise FuraoError(f"unknown preset {name!r}: use one of " + ", ".join(PRESET_NAMES))
    return dict(PRESETS[name].fields)


#: Radii (pixels) of the preset table: the defaults' lengths on the benchmark's 256² fur (12 px)
#: and on a 512² texture (24 px).
TABLE_RADII: tuple[float, ...] = (12.0, 24.0)


def _matches(row: Mapping[str, Any], fields: Mapping[str, Any]) -> bool:
    return all(row.get(k) == v for k, v in fields.items()
               if k in ("method", "slices", "steps", "samples", "blur"))


def measured(rows: list[dict[str, Any]], backend: str,
             radius: float) -> dict[str, dict[str, Any] | None]:
    """Each preset's row of a ``furao bench error`` result on ``backend`` at ``radius`` px
    (None if absent)."""
    return {name: next((r for r in rows if r.get("backend") == backend
                        and r.get("radius") == radius and _matches(r, preset.fields)), None)
            for name, preset in PRESETS.items()}


def table_markdown(result: Mapping[str, Any], backend: str = "opencl:pocl") -> str:
    """The preset table (settings; RMSE against the reference AO, mean ± spread over seeds,
    and time at each of :data:`TABLE_RADII`) as Markdown."""
    rows = list(result.get("rows", []))
    found = {radius: measured(rows, backend, radius) for radius in TABLE_RADII}
    head = " | ".join(f"RMSE, R = {r:g} px | ms/MP, R = {r:g} px" for r in TABLE_RADII)
    lines = [f"| preset | settings | {head} |",
             "|---|---|" + "---|---|" * len(TABLE_RADII)]
    for name, preset in PRESETS.items():
        settings = ", ".join(f"{k}={v}" for k, v in preset.fields.items())
        cells = []
        for radius in TABLE_RADII:
            row = found[radius][name]
            cells += (["not measured", ""] if row is None else
                      [f"{row['rmse_mean']:.4f} ± {row['rmse_std']:.4f}",
                       f"{row['ms_per_mp']:.0f}"])
        lines.append(f"| {name} | {settings} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def update_doc(doc: Path, table: str) -> None:
    """Replace the text between ``<!-- presets:table -->`` and ``<!-- /presets:table -->``."""
    text = doc.read_text(encoding="utf-8")
    start, end = "<!-- presets:table -->", "<!-- /presets:table -->"
    if start not in text or end not in text:
        raise FuraoError(f"{doc} has no {start} … {end} markers")
    head, rest = text.split(start, 1)
    doc.write_text(head + start + "\n" + table + "\n" + end + rest.split(end, 1)[1],
                   encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="print the preset table from bench error")
    from .io import path_arg

    parser.add_argument("result", nargs="?", default="benchmarks/results/error.json",
                        type=path_arg)
    parser.add_argument("--backend", default="opencl:pocl")
    parser.add_argument("--doc", type=path_arg,
                        help="rewrite the table in this Markdown file")
    args = parser.parse_args(argv)
    table = table_markdown(json.loads(args.result.read_text()), args.backend)
    if args.doc is not None:
        update_doc(args.doc, table)
    else:
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

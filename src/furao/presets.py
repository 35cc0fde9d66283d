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
    "draft": Preset("draft", "fast previews: SAO with 8 samples, no denoise",
                    MappingProxyType({"method": "sao", "samples": 8, "blur": 0})),
    "default": Preset("default", "the library's defaults: hemisphere, 64 samples, 4×4 denoise",
                      MappingProxyType({"method": "hemisphere", "samples": 64, "blur": 4})),
    "quality": Preset("quality", "final bakes: hemisphere with 128 samples, no denoise (the "
                      "lowest error against the reference AO of the measured presets)",
                      MappingProxyType({"method": "hemisphere", "samples": 128, "blur": 0})),
})
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def preset_fields(name: str) -> dict[str, Any]:
    """The SSAOParams fields preset ``name`` sets; raises for an unknown name."""
    if name not in PRESETS:
        raise FuraoError(f"unknown preset {name!r}: use one of " + ", ".join(PRESET_NAMES))
    return dict(PRESETS[name].fields)


def measured(rows: list[dict[str, Any]], backend: str) -> dict[str, dict[str, Any] | None]:
    """Each preset's row of a ``furao bench error`` result on ``backend`` (None if absent)."""
    found: dict[str, dict[str, Any] | None] = {}
    for name, preset in PRESETS.items():
        f = preset.fields
        found[name] = next((r for r in rows if r.get("backend") == backend
                            and r.get("method") == f["method"]
                            and r.get("samples") == f["samples"]
                            and r.get("blur") == f["blur"]), None)
    return found


def table_markdown(result: Mapping[str, Any], backend: str = "opencl:pocl") -> str:
    """The preset table (settings, error against the reference AO, time) as Markdown."""
    rows = measured(list(result.get("rows", [])), backend)
    size = result.get("config", {}).get("size", "?")
    lines = [f"| preset | settings | RMSE vs reference AO | corr. | ms at {size}² "
             f"({backend}) |", "|---|---|---|---|---|"]
    for name, row in rows.items():
        settings = ", ".join(f"{k}={v}" for k, v in PRESETS[name].fields.items())
        if row is None:
            lines.append(f"| {name} | {settings} | not measured | | |")
            continue
        lines.append(f"| {name} | {settings} | {row['reference_rmse']:.4f} | "
                     f"{row['reference_corr']:.3f} | {row['time_ms']:.2f} |")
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
    parser.add_argument("result", nargs="?", default="benchmarks/results/error.json")
    parser.add_argument("--backend", default="opencl:pocl")
    parser.add_argument("--doc", type=Path, help="rewrite the table in this Markdown file")
    args = parser.parse_args(argv)
    table = table_markdown(json.loads(Path(args.result).read_text()), args.backend)
    if args.doc is not None:
        update_doc(args.doc, table)
    else:
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

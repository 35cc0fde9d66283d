"""Markdown tables from benchmark results (for docs/benchmarks.md).

``python -m furao.bench.report DIR [DIR ...]`` prints the tables of every table.json,
error.json, scaling.json and height.json found in the folders given.

``python -m furao.bench.report --doc docs/benchmarks.md --cpu DIR [--gpu DIR]`` rewrites the
generated sections of the document, the text between ``<!-- bench:KEY -->`` and
``<!-- /bench:KEY -->`` (KEY: table, error, error-summary, scaling, height from the CPU
folder; table-gpu from the GPU folder), leaving the prose around them as it is.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .error import error_md, error_summary_md  # the error report renders itself
from .meta import cpu_isa


def _ms(v: float | None) -> str:
    if v is None:
        return "–"
    return f"{v:.4g}" if v < 1000 else f"{v:,.0f}"


def _cell(text: str, width: int = 70) -> str:
    text = str(text).replace("|", "/")
    return text if len(text) <= width else text[:width - 1] + "…"


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c, 110) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def machine_line(result: dict[str, Any]) -> str:
    m = result["machine"]
    gpus = "; GPUs: " + ", ".join(m["gpus"]) if m.get("gpus") else ""
    pk = m.get("packages", {})
    versions = ", ".join(f"{k} {pk[k]}" for k in ("numpy", "warp-lang", "pyopencl") if k in pk)
    isa = cpu_isa(m)
    cpu = f"{m['cpu']}, {isa}" if isa else m["cpu"]
    config = result.get("config", {})
    quick = (f" (quick run, {config['width']}×{config['height']})"
             if result.get("quick") and "width" in config else
             " (quick run)" if result.get("quick") else "")
    return (f"{cpu} ({m['cpu_count']} logical cores, {m.get('memory_gib')} GiB){gpus}; "
            f"Python {m['python']}, {versions}; run {m['time_utc']}{quick}")


def table_md(result: dict[str, Any]) -> str:
    """Stage × backend medians (ms) and the ratio to the paper; then the L* peers."""
    rows = result["rows"]
    planned = result.get("config", {}).get("repeats", 20)  # fewer: cut short by the budget
    failed = "".join(f"\n\nFailed: {f['backend']}: {f['error']}" for f in result.get("failed", []))
    if not rows:
        return "No backend finished." + failed
    names = list(dict.fromkeys(r["backend"] for r in rows))
    stages = list(dict.fromkeys(r["stage"] for r in rows))
    by = {(r["backend"], r["stage"]): r for r in rows}
    what = {r["stage"]: r["what"] for r in rows}
    body = []
    for s in stages:
        cells = [what[s]]
        for n in names:
            r = by.get((n, s))
            if r is None:
                cells.append("–")
                continue
            ratio = "" if "ratio_vs_paper" not in r else f" (×{_ms(r['ratio_vs_paper'])})"
            runs = f" [{r['repeats']}]" if r["repeats"] < planned else ""
            device = "" if r.get("device_ms") is None else f"; device {_ms(r['device_ms'])}"
            if r.get("device_span_ms") is not None:
                device += f", back to back {_ms(r['device_span_ms'])}"
            cells.append(f"{_ms(r['median_ms'])}{ratio}{device}{runs}")
        paper = next((by[(n, s)].get("paper_ms") for n in names if (n, s) in by), None)
        cells.append(_ms(paper) if paper else "")
        body.append(cells)
    clocks = {n: by[(n, stages[0])]["clock"] for n in names}
    header = ["stage (ms, median call; device)"] + [f"{n} [{clocks[n]}]" for n in names] \
        + ["paper GTX 1080"]
    out = [_md(header, body)]
    ratios = {pair: per for pair, per in (result.get("device_ratio") or {}).items()
              if any(v is not None for v in per.values())}
    for pair, per in (result.get("device_span_ratio") or {}).items():
        if ratios.get(pair) not in (None, per):
            ratios[f"{pair}, back to back"] = per
    if ratios:
        rrows = [[what[s]] + [("–" if per.get(s) is None else f"{per[s]:.2f}×")
                              for per in ratios.values()] for s in stages]
        out.append(_md(["device time ratio"] + list(ratios), rrows))
    peers = [p for p in result["peers"] if "median_ms" in p]
    if peers:
        def paper_ratio(r: dict[str, Any]) -> str:
            return f"{r['ratio_vs_paper']:.3g}" if "ratio_vs_paper" in r else "–"

        def lstar_error(r: dict[str, Any]) -> str:
            return f"{r['max_abs_dlstar']:.2e}" if "max_abs_dlstar" in r else "–"

        # furao's L* and L*a*b* rows beside the peers that do the same work
        ours = [(n, s, by[(n, s)]) for s in ("lstar", "lab") for n in names if (n, s) in by]
        prow = [[f"furao {n}", "L*" if s == "lstar" else "L*a*b*", _cell(r["device"], 48),
                 _ms(r["median_ms"]), paper_ratio(r), lstar_error(r)] for n, s, r in ours]
        # results from before the key: PyTorch's kernel is L* only, the libraries convert all
        prow += [[p["peer"], p.get("computes") or ("L*" if p["peer"].startswith("PyTorch")
                                                   else "L*a*b*"), _cell(p["device"], 48),
                  _ms(p["median_ms"]), paper_ratio(p), lstar_error(p)] for p in peers]
        out.append(_md(["L* at the same size", "computes", "device", "ms (median)",
                        "× paper", "max abs ΔL* vs colour-science"], prow))
    skipped = [f"{p['peer']}: {p['skipped']}" for p in result["peers"] if "skipped" in p]
    if skipped:
        out.append("Skipped peers: " + "; ".join(skipped) + ".")
    return "\n\n".join(out) + failed


def scaling_md(result: dict[str, Any]) -> str:
    """Log-log slopes per backend and stage."""
    body = [[name, k, f"{v:.3f}"] for name, d in result["slopes"].items() for k, v in d.items()]
    out = [_md(["backend", "stage vs sweep", "log-log slope"], body)]
    for sweep, key, unit in (("pixels", "megapixels", "MP"), ("samples", "samples", "N =")):
        rows = [r for r in result["rows"] if r["sweep"] == sweep]
        xs = sorted({r[key] for r in rows})
        groups: dict[tuple[str, str], dict[float, float]] = {}
        for r in rows:
            groups.setdefault((r["backend"], r["stage"]), {})[r[key]] = r["time_ms"]
        out.append(_md([f"ms (median) at {unit}"] + [f"{x:.3g}" for x in xs],
                       [[f"{b} {s}"] + [_ms(g.get(x)) for x in xs]
                        for (b, s), g in groups.items()]))
    return "\n\n".join(out)


def height_summary_md(result: dict[str, Any]) -> str:
    from .height import summary_md  # the height study writes its own tables

    return summary_md(result)


def sections(folder: Path, gpu: Path | None = None) -> dict[str, str]:
    """The generated sections of docs/benchmarks.md, by key."""
    out: dict[str, str] = {}

    def load(d: Path, name: str) -> dict[str, Any] | None:
        path = d / f"{name}.json"
        return json.loads(path.read_text()) if path.is_file() else None

    if (r := load(folder, "table")) is not None:
        out["table"] = f"Machine: {machine_line(r)}.\n\n{table_md(r)}"
    if (r := load(folder, "error")) is not None:
        out["error"] = f"Machine: {machine_line(r)}.\n\n" + "\n\n".join(
            error_md(r, n) for n in dict.fromkeys(x["backend"] for x in r["rows"]))
        out["error-summary"] = error_summary_md(r)
    if (r := load(folder, "scaling")) is not None:
        out["scaling"] = f"Machine: {machine_line(r)}.\n\n{scaling_md(r)}"
    if (r := load(folder, "height")) is not None:
        out["height"] = height_summary_md(r)
    if gpu is not None and (r := load(gpu, "table")) is not None:
        out["table-gpu"] = f"Machine: {machine_line(r)}.\n\n{table_md(r)}"
    return out


def update_doc(doc: Path, folder: Path, gpu: Path | None = None) -> list[str]:
    """Rewrite the generated sections of ``doc``; return the keys replaced."""
    from ..io import write_bytes

    text = doc.read_text()
    done = []
    for key, body in sections(folder, gpu).items():
        begin, end = f"<!-- bench:{key} -->", f"<!-- /bench:{key} -->"
        if begin in text and end in text:
            head, rest = text.split(begin, 1)
            _, tail = rest.split(end, 1)
            text = f"{head}{begin}\n{body}\n{end}{tail}"
            done.append(key)
    write_bytes(doc, text.encode("utf-8"))
    return done


#: The reports a result folder may hold, and how each prints.
REPORTS = {"table": table_md, "error": error_md, "scaling": scaling_md,
           "height": height_summary_md}


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from ..io import path_arg

    p = argparse.ArgumentParser(
        prog="python -m furao.bench.report",
        description="Print the tables of benchmark result folders (their table, error, "
                    "scaling and height JSON), or refresh a document's generated sections.")
    p.add_argument("folders", nargs="*", type=path_arg,
                   help="result folders to print (default: benchmarks/results)")
    p.add_argument("--doc", type=path_arg,
                   help="rewrite this document's <!-- bench:KEY --> sections instead")
    p.add_argument("--cpu", type=path_arg,
                   help="with --doc: the CPU results folder (default: benchmarks/results)")
    p.add_argument("--gpu", type=path_arg, help="with --doc: the GPU results folder")
    ns = p.parse_args(argv)

    def results(folder: Path, option: str, names: Sequence[str] = tuple(REPORTS)) -> None:
        if not folder.is_dir():
            p.error(f"{option}{folder} is not a folder")
        if not any((folder / f"{n}.json").is_file() for n in names):
            p.error(f"{option}{folder} holds none of " + ", ".join(f"{n}.json" for n in names))

    if ns.doc is None:
        if ns.cpu is not None or ns.gpu is not None:
            p.error("--cpu and --gpu go with --doc")
        folders = ns.folders or [Path("benchmarks/results")]
        for folder in folders:
            results(folder, "")
        for folder in folders:
            for name, fn in REPORTS.items():
                path = folder / f"{name}.json"
                if path.is_file():
                    result = json.loads(path.read_text())
                    print(f"### {name} ({path})\n\n{machine_line(result)}\n\n{fn(result)}\n")
        return 0
    if ns.folders:
        p.error("with --doc, give the folders as --cpu and --gpu")
    if not ns.doc.is_file():
        p.error(f"--doc {ns.doc}: no such file")
    cpu = ns.cpu or Path("benchmarks/results")
    results(cpu, "--cpu ")
    if ns.gpu is not None:
        results(ns.gpu, "--gpu ", ("table",))
    print("updated: " + ", ".join(update_doc(ns.doc, cpu, ns.gpu)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

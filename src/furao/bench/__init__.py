"""The benchmark harness behind ``furao bench table|error|scaling|height``.

- :mod:`.timing` — warm-up + medians on the backend's clock (device events where offered);
- :mod:`.meta` — machine, versions and devices recorded in every result;
- :mod:`.output` — atomic JSON / CSV / PNG writing, progress bars;
- :mod:`.table`, :mod:`.error`, :mod:`.scaling`, :mod:`.height` — one report each.

Each ``run_*`` writes ``<name>.json`` (+ CSV, PNG) into the output folder and returns the result.
"""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..io import path_arg
from ..validation import FuraoError
from .timing import EventTimer, Timing, device_timer, measure

__all__ = ["COMMANDS", "EventTimer", "Timing", "add_parser", "device_timer", "main", "measure",
           "run"]

#: Default output folder (relative to the working directory).
DEFAULT_OUT = Path("benchmarks") / "results"


def _runner(name: str) -> Callable[..., dict[str, Any]]:
    if name == "table":
        from .table import run_table
        return run_table
    if name == "error":
        from .error import run_error
        return run_error
    if name == "scaling":
        from .scaling import run_scaling
        return run_scaling
    from .height import run_height
    return run_height


#: Report name → what it measures.
COMMANDS: dict[str, str] = {
    "table": "every stage and the frame at 1920×1080, N = 64, vs the paper's GTX 1080; "
             "L* peers (OpenCV, scikit-image, colour-science, PyTorch)",
    "error": "time vs error of the three estimators (8 seeds, R = 6, 12, 24) vs ray-traced AO",
    "scaling": "time vs pixels (0.25-8 MP) and vs N, with log-log slopes",
    "height": "L*-height vs the true height of the built-in fur, and the AO error it causes",
}


#: Reports that run on one backend of their own, and why.
SINGLE_BACKEND: dict[str, str] = {
    "height": "it compares heights, not backends, on the NumPy float64 reference",
}


def run(name: str, out: Path = DEFAULT_OUT, *, quick: bool = False,
        backends: list[str] | None = None, show: bool = True) -> dict[str, Any]:
    """Run one report (see :data:`COMMANDS`) into folder ``out``."""
    from ..io import check_file_target, check_outdir

    if name not in COMMANDS:
        raise ValueError(f"unknown benchmark {name!r}: use one of {', '.join(COMMANDS)}")
    check_outdir(out)  # before the benchmark runs, not after
    for suffix in (".json", ".csv"):
        check_file_target(Path(out) / f"{name}{suffix}", "result file")
    if name in SINGLE_BACKEND and backends:
        raise FuraoError(f"--backends does not apply to bench {name}: {SINGLE_BACKEND[name]}")
    twice = sorted(b for b, count in Counter(backends or ()).items() if count > 1)
    if twice:
        raise FuraoError(f"--backends names {', '.join(twice)} more than once: give each "
                         "backend once")
    return _runner(name)(Path(out), quick=quick, backend_names=backends, show=show)


def _add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true",
                   help="small sizes and few repeats (a smoke test, under a minute)")
    p.add_argument("--backends", nargs="+", metavar="NAME",
                   help="backend names (default: every available one)")
    p.add_argument("--out", type=path_arg, default=DEFAULT_OUT,
                   help="output folder [%(default)s]")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _run_args(args: argparse.Namespace) -> int:
    from .output import log

    result = run(args.report, args.out, quick=args.quick, backends=args.backends,
                 show=not args.no_progress)
    written = [f"{args.report}.json", f"{args.report}.csv", *result.get("figures", [])]
    log(f"wrote {', '.join(str(Path(args.out) / w) for w in written)}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Installer for ``furao bench`` (see :data:`furao.cli.COMMANDS`)."""
    p = sub.add_parser("bench", help="benchmarks: table | error | scaling | height",
                       description="Run one benchmark report; results (JSON, CSV, PNG) go to "
                                   "--out. " + " ".join(f"{k}: {v}." for k, v in
                                                         COMMANDS.items()))
    p.add_argument("report", choices=list(COMMANDS))
    _add_options(p)
    p.set_defaults(run=_run_args)


def main(report: str, argv: Sequence[str] | None = None) -> int:
    """Entry point of the thin scripts benchmarks/bench_<report>.py: ``furao bench REPORT``,
    with its one-line errors and exit status."""
    import sys

    from ..cli import main as cli_main

    args = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog=f"bench_{report}.py",
                                description=f"The same as `furao bench {report}`: "
                                            f"{COMMANDS[report]}.")
    _add_options(p)
    p.parse_args(args)  # the script's own usage, --help and errors
    return cli_main(["bench", report, *args])

"""Writing results (JSON, CSV, PNG, all atomic) and progress bars."""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..io import write_bytes

T = TypeVar("T")


def _clean(value: Any) -> Any:
    """JSON-safe copy: NumPy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def write_json(path: Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` as indented UTF-8 JSON, atomically."""
    text = json.dumps(_clean(payload), indent=2, ensure_ascii=False) + "\n"
    return write_bytes(path, text.encode("utf-8"))


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """Write rows (dicts with the same keys, first row's order) as CSV, atomically."""
    buf = io.StringIO()
    if rows:
        keys = list(rows[0])
        for row in rows[1:]:
            keys.extend(k for k in row if k not in keys)
        writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in keys})
    return write_bytes(path, buf.getvalue().encode("utf-8"))


def _fmt(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return "" if not math.isfinite(float(value)) else f"{float(value):.6g}"
    return "" if value is None else value


def save_figure(path: Path, figure: Any) -> Path:
    """Save a matplotlib figure as PNG, atomically, and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    return write_bytes(path, buf.getvalue())


def have_matplotlib() -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ImportError:
        return False
    return True


def progress(items: Iterable[T], desc: str, total: int | None = None,
             enabled: bool = True) -> Iterator[T]:
    """Iterate with a tqdm bar on stderr when tqdm is installed (and ``enabled``)."""
    if enabled:
        try:
            from tqdm import tqdm
        except ImportError:
            pass
        else:
            yield from tqdm(items, desc=desc, total=total, file=sys.stderr, leave=False,
                            dynamic_ncols=True)
            return
    yield from items


def log(message: str) -> None:
    """A line of progress on stderr (through tqdm when installed, so bars stay intact)."""
    try:
        from tqdm import tqdm
    except ImportError:
        print(message, file=sys.stderr, flush=True)
    else:
        tqdm.write(message, file=sys.stderr)


def script_main(main: Callable[[], int]) -> int:
    """Run a benchmark script's ``main``: a refused value (:class:`furao.FuraoError`) prints
    one line, ``SCRIPT: error: …``, and exits 2, as the ``furao`` commands do."""
    from ..validation import FuraoError

    try:
        return main()
    except FuraoError as exc:
        print(f"{Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        return 2

"""What every result records: the machine, library versions and the backends' devices."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import importlib
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

#: Python packages whose versions are recorded (import name → label).
PACKAGES: dict[str, str] = {
    "numpy": "numpy", "warp": "warp-lang", "pyopencl": "pyopencl", "cv2": "opencv",
    "skimage": "scikit-image", "colour": "colour-science", "torch": "torch",
    "matplotlib": "matplotlib", "tqdm": "tqdm", "scipy": "scipy",
}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: The CPU features that change kernel speed (the vector width PoCL and Warp compile for).
CPU_FEATURES = ("avx512f", "avx2", "fma", "avx", "sse4_2")


def _cpu_details() -> dict[str, Any]:
    """Family, model and stepping, and which of :data:`CPU_FEATURES` the CPU has: two hosts
    with the same model name may differ in vector width, which moves CPU timings by 2-4×."""
    details: dict[str, Any] = {}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return details
    for line in text.splitlines():
        key, _, value = (part.strip() for part in line.partition(":"))
        if key in ("cpu family", "model", "stepping") and key not in details:
            details[key.replace(" ", "_")] = value
        elif key == "flags" and "features" not in details:
            flags = set(value.split())
            details["features"] = [f for f in CPU_FEATURES if f in flags]
    return details


def cpu_isa(machine_info: dict[str, Any]) -> str | None:
    """"AVX-512", "AVX2", … from a result's machine record (None where it was not kept)."""
    features = machine_info.get("cpu_details", {}).get("features")
    if features is None:
        return None
    for flag, label in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX")):
        if flag in features:
            return label
    return "no AVX"


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError):
        pass
    return None


def _gpus() -> list[str]:
    """NVIDIA GPUs as nvidia-smi names them (name, memory, driver), if it is there."""
    exe = shutil.which("nvidia-smi")
    if exe is None:
        return []
    try:
        out = subprocess.run([exe, "--query-gpu=name,memory.total,driver_version",
                              "--format=csv,noheader"], capture_output=True, text=True,
                             timeout=20, check=False)
    except (OSError, subprocess.SubprocessError):
        return []
    return [line.strip() for line in out.stdout.splitlines() if line.strip()]


def _version(module: str) -> str | None:
    try:
        mod = importlib.import_module(module)
    except Exception:  # noqa: BLE001 - a missing or broken package is simply not recorded
        return None
    return str(getattr(mod, "__version__", "unknown"))


def _git() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[3]
    exe = shutil.which("git")
    if exe is None or not (root / ".git").exists():
        return {}
    try:
        head = subprocess.run([exe, "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=False).stdout.strip()
        status = subprocess.run([exe, "-C", str(root), "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return {}
    modified = sorted(line[3:] for line in status.splitlines() if line.strip())
    # results and docs change as a run writes them; the code they came from is the rest
    code = [m for m in modified if not m.startswith(("benchmarks/results/", "docs/"))
            and m not in ("CHANGELOG.md", "README.md")]
    return {"commit": head, "dirty": bool(modified), "code_modified": code} if head else {}


def load_average() -> list[float] | None:
    """1-, 5- and 15-minute load averages (other work on the machine skews host timings)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def machine(load_at_start: list[float] | None = None) -> dict[str, Any]:
    """Host, CPU, memory, GPUs, Python and package versions, load, time of the run (UTC)."""
    from .. import __version__

    threads = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                          "OPENBLAS_NUM_THREADS", "FURAO_BACKEND")
               if k in os.environ}
    info: dict[str, Any] = {
        "time_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "host": platform.node(),
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_details": _cpu_details(),
        "cpu_count": os.cpu_count(),
        "memory_gib": _memory_gib(),
        "gpus": _gpus(),
        "python": sys.version.split()[0],
        "furao": __version__,
        "packages": {label: v for mod, label in PACKAGES.items()
                     if (v := _version(mod)) is not None},
        "environment": threads,
        "load_average_start": load_at_start,
        "load_average_end": load_average(),
    }
    git = _git()
    if git:
        info["git"] = git
    return info


def record(params: Any) -> dict[str, Any]:
    """A dataclass of settings (``SSAOParams``, …) as JSON values under its public field
    names: a relative length as its text ("4.6875%"), tuples as lists."""
    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        if isinstance(value, (bool, int, float, str)) or value is None:
            return value
        return str(value)

    return {f.name: plain(getattr(params, f.name)) for f in dataclasses.fields(params)}


def backend_info(backend: Any) -> dict[str, Any]:
    """Name, precision and device of one :class:`furao.backends.Backend`."""
    impl = backend.impl
    info: dict[str, Any] = {"name": backend.name, "precision": backend.precision,
                            "device": backend.device}
    # the options a result depends on (WarpOptions, OpenCLOptions), and the OpenCL shape
    options = getattr(impl, "options", None)
    if dataclasses.is_dataclass(options) and not isinstance(options, type):
        info["options"] = {k: list(v) if isinstance(v, tuple) else v
                           for k, v in dataclasses.asdict(options).items()}
    shape = getattr(impl, "kernel_shape", None)
    if shape is not None:
        info["kernel_shape"] = shape
    return info


def registry() -> list[dict[str, Any]]:
    """Every backend device the registry lists, available or not, with the reason."""
    from .. import backends

    return [{"name": i.name, "available": i.available, "description": i.description,
             "reason": i.reason} for i in backends.describe()]

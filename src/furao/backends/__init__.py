"""The backend registry: names → lazily imported backend modules.

Names carry their device: ``"numpy"``, ``"warp:cpu"``, ``"warp:cuda:0"``, ``"opencl:pocl"``,
``"opencl:<device substring>"``. :func:`get` picks, in order, the name given, the
``FURAO_BACKEND`` environment variable, or the fastest available backend.

A backend module provides ``devices() -> list[DeviceInfo]`` and
``create(name, precision) -> ComputeBackend``; importing it may fail (its package is not
installed), which makes its devices unavailable with the reason, never an error here.
"""

from __future__ import annotations

import importlib
import threading
from dataclasses import dataclass
from types import ModuleType

from ..params import PRECISIONS, check_choice
from ..validation import FuraoError
from .base import Backend, ComputeBackend, DeviceClock
from .options import OpenCLOptions, WarpOptions, backend_from_env

__all__ = ["Backend", "ComputeBackend", "DeviceClock", "DeviceInfo", "OpenCLOptions", "WarpOptions",
           "available", "check", "describe", "get"]

#: Backend family → (module, the extra that installs what it needs).
FAMILIES: dict[str, tuple[str, str]] = {
    "numpy": ("furao.backends.numpy_backend", ""),
    "warp": ("furao.backends.warp", "warp"),
    "opencl": ("furao.backends.opencl", "opencl"),
}
ENV_VAR = "FURAO_BACKEND"
#: The options class of each family that takes options.
OPTIONS: dict[str, type] = {"warp": WarpOptions, "opencl": OpenCLOptions}


@dataclass(frozen=True)
class DeviceInfo:
    """One backend device as the registry lists it."""

    name: str
    available: bool
    reason: str = ""
    """Why it is unavailable (empty when available)."""
    description: str = ""
    rank: int = 100
    """Expected speed order for "fastest available": lower is faster."""
    precisions: tuple[str, ...] = ("float32",)


_lock = threading.Lock()
_instances: dict[tuple[str, str, object], Backend] = {}


def _module(family: str) -> tuple[ModuleType | None, str]:
    module_name, extra = FAMILIES[family]
    try:
        return importlib.import_module(module_name), ""
    except ImportError as exc:
        hint = f" (pip install 'furao[{extra}]')" if extra else ""
        return None, f"{exc.name or exc} is not installed{hint}"


def describe() -> list[DeviceInfo]:
    """Every backend device this machine could have, available or not, with the reason."""
    infos: list[DeviceInfo] = []
    for family in FAMILIES:
        module, reason = _module(family)
        if module is None:
            infos.append(DeviceInfo(name=family, available=False, reason=reason))
            continue
        try:
            infos.extend(module.devices())
        except Exception as exc:  # noqa: BLE001 - a broken driver must not break the listing
            infos.append(DeviceInfo(name=family, available=False,
                                    reason=f"{type(exc).__name__}: {exc}"))
    return infos


def available(precision: str | None = None) -> list[str]:
    """Names of the usable backends, fastest first (optionally only those with ``precision``)."""
    infos = [i for i in describe() if i.available
             and (precision is None or precision in i.precisions)]
    return [i.name for i in sorted(infos, key=lambda i: i.rank)]


def resolve(name: str | None = None, precision: str = "float32") -> str:
    """The backend name :func:`get` would use for ``name`` (given, else FURAO_BACKEND, else
    the fastest available); raises for a name of no known family."""
    from_env = name is None and backend_from_env() is not None
    if name is None:
        name = backend_from_env()
    if name is None:
        names = available(precision)
        if not names:
            raise FuraoError(f"no backend supports precision {precision!r} on this machine")
        return names[0]
    if not isinstance(name, str):
        raise FuraoError(f"backend must be a name such as 'numpy' or 'warp:cuda:0', got "
                         f"{type(name).__name__}")
    name = name.strip()
    if name.split(":", 1)[0] not in FAMILIES:
        where = f" (from {ENV_VAR})" if from_env else ""
        raise FuraoError(
            f"unknown backend {name!r}{where}: use one of {', '.join(FAMILIES)} "
            "(with a device, e.g. 'warp:cuda:0' or 'opencl:pocl')"
        )
    return name


def check(name: str | None = None, precision: str = "float32") -> str:
    """The name :func:`get` would use, checked against this machine's listing (available,
    with ``precision``) without creating the backend; raises :class:`FuraoError` naming why
    not. A name that picks a device by a substring ("opencl:nvidia") is created to check it."""
    check_choice("backends.check", "precision", precision, PRECISIONS)
    name = resolve(name, precision)
    info = next((i for i in describe() if i.name == name), None)
    if info is None:
        return get(name, precision).name
    if not info.available:
        raise FuraoError(f"backend {name!r} is unavailable: {info.reason}")
    if precision not in info.precisions:
        raise FuraoError(f"backend {name!r} computes in {', '.join(info.precisions)}, not "
                         f"{precision}")
    return name


def get(name: str | None = None, precision: str = "float32",
        options: WarpOptions | OpenCLOptions | None = None) -> Backend:
    """The backend ``name`` (see module doc) at ``precision`` with ``options`` (the family's
    options class, None for the defaults), created once per (name, precision, options) and
    reused."""
    check_choice("backends.get", "precision", precision, PRECISIONS)
    name = resolve(name, precision)
    family = name.split(":", 1)[0]
    wanted = OPTIONS.get(family)
    if options is not None and (wanted is None or not isinstance(options, wanted)):
        kind = wanted.__name__ if wanted is not None else "None"
        raise FuraoError(f"options for backend {name!r} must be {kind}, "
                         f"got {type(options).__name__}")
    if wanted is not None and options is None:
        options = wanted()
    key = (name, precision, options)
    with _lock:
        if key in _instances:
            return _instances[key]
        module, reason = _module(family)
        if module is None:
            raise FuraoError(f"backend {name!r} is unavailable: {reason}")
        impl = (module.create(name, precision) if wanted is None
                else module.create(name, precision, options))
        backend = Backend(impl)
        _instances[key] = backend
        _instances.setdefault((impl.name, precision, options), backend)
        return backend

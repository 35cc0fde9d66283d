"""Config files for ``furao render``: TOML in, TOML out, checked against the command's options.

A config file holds any of the command's long options as top-level keys, spelled as on the
command line without the dashes (``height-scale = 24.0``; ``height_scale`` is accepted
too), plus ``inputs`` for the images. Values are checked the way the flags are: an unknown
key or a bad value is a one-line error naming the file and the key. The layers, each
overriding the one before: built-in defaults, the config's ``preset``, the config's other
keys, a ``--preset`` flag, then every explicit flag. ``--save-config`` writes the effective
options of a run, which read back give the same run.

A config file's paths (``inputs``, ``outdir``, a mesh ``model``, ``flow-map``) are relative
to the file's folder, with ``~`` for the home folder, so that a project folder holding its
config and its photos bakes the same from wherever it is run; ``--save-config`` writes them
relative to the saved file's folder.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .io import write_bytes
from .params import Length
from .presets import preset_fields
from .validation import FuraoError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Options never read from or written to a config file.
NOT_SAVED = frozenset({"help", "config", "save_config"})
#: Options a config file may hold but ``--save-config`` does not write: they say how this one
#: run goes (redo every image), not what it makes.
THIS_RUN_ONLY = frozenset({"force"})
#: Options holding paths, which a config file gives relative to its own folder.
PATH_OPTIONS = ("inputs", "outdir", "model", "flow_map")


def _is_path(dest: str, value: str) -> bool:
    """Whether ``value`` of option ``dest`` is a path (a model may name a built-in shape)."""
    if dest == "model":
        from .scene.geometry import BUILTIN

        return value not in BUILTIN
    return True


def _from_folder(folder: Path, dest: str, value: str) -> str:
    """``value`` as the command line would give it (relative to the working folder where it
    was relative to the file's), for a config file in ``folder``. ``..`` is taken
    lexically, as :func:`_to_folder` writes it (through a linked folder too)."""
    if not _is_path(dest, value):  # ``~`` was expanded by the option's type (io.user_path)
        return value
    if os.path.isabs(value) or folder == Path("."):
        return _literal_tilde(value)
    try:
        base = os.path.relpath(os.path.abspath(folder))
    except ValueError:  # another drive (Windows)
        base = os.path.abspath(folder)
    plain = os.path.normpath(os.path.join(base, value))
    if dest == "inputs" and glob.has_magic(value) and not os.path.exists(plain):
        # a pattern: the folder's own name is not one, whatever it holds ("shoot [2]/")
        return _literal_tilde(os.path.normpath(os.path.join(glob.escape(base), value)))
    return _literal_tilde(plain)


def _literal_tilde(value: str) -> str:
    """A relative path that starts with a folder named ``~`` as ``./~/…``, so that it is not
    read as the home folder: written into a config file, or handed to the parser as a
    default, which the option's type (:func:`furao.io.user_path`) reads again."""
    return os.path.join(os.curdir, value) if value.startswith("~") else value


def _to_folder(folder: Path, dest: str, value: str) -> str:
    """``value`` as the command line gives it, written for a config file in ``folder``
    (a relative path that starts with ``~`` gets ``./``, so that it is not read as home)."""
    if not _is_path(dest, value) or os.path.isabs(value):
        return value
    if folder != Path("."):
        try:
            value = os.path.relpath(os.path.abspath(value), os.path.abspath(folder))
        except ValueError:  # another drive (Windows): no relative path
            return os.path.abspath(value)
    return _literal_tilde(value)


def _paths(values: dict[str, Any], move: Any, folder: Path) -> dict[str, Any]:
    """``values`` with each path option's value(s) passed through ``move(folder, dest, v)``."""
    out = dict(values)
    for key, value in values.items():
        dest = key.replace("-", "_")
        if dest not in PATH_OPTIONS or value is None:
            continue
        out[key] = ([move(folder, dest, v) for v in value] if isinstance(value, list)
                    else move(folder, dest, value))
    return out


def _actions(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.dest not in NOT_SAVED
            and a.dest != argparse.SUPPRESS}


def read_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The top-level table of a TOML file; one-line errors for a missing or invalid file."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FuraoError(f"config file not found: {p}") from None
    except IsADirectoryError:
        raise FuraoError(f"config file {p} is a folder: give a .toml file") from None
    except OSError as exc:
        raise FuraoError(f"cannot read config file {p}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise FuraoError(f"config file {p} is not valid TOML: {exc}") from None


def _scalar(action: argparse.Action, value: Any) -> Any:
    """One value converted like its flag would be; raises ValueError with the reason."""
    kind = action.type
    if isinstance(value, (dict, list)) or isinstance(value, bool) and kind is not None:
        wanted = {int: "integer", float: "number"}.get(kind, "value")  # type: ignore[call-overload]
        raise ValueError(f"expected a single {wanted}, got {value!r}")
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"expected an integer, got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"expected a number, got {value!r}")
        value = float(value)
    elif callable(kind):
        try:
            value = kind(str(value))
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise ValueError(str(exc)) from None
    elif not isinstance(value, str):
        raise ValueError(f"expected a string, got {value!r}")
    if action.choices is not None and value not in action.choices:
        raise ValueError(f"{value!r} is not one of " + ", ".join(map(str, action.choices)))
    return value


def _convert(action: argparse.Action, value: Any) -> Any:
    if action.nargs == 0:  # store_true / store_false
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {value!r}")
        return value
    if action.nargs in ("*", "+") or isinstance(action, argparse._AppendAction):
        items = value if isinstance(value, list) else [value]
        return [_scalar(action, v) for v in items]
    if isinstance(value, list) and action.type is not None and action.type not in (int, float):
        # a vector (x,y,z) or a frame size (WxH) written as an array
        errors = []
        for separator in (",", "x"):
            try:
                return _scalar(action, separator.join(str(v) for v in value))
            except ValueError as exc:
                errors.append(exc)
        raise errors[0]
    return _scalar(action, value)


def check_config(parser: argparse.ArgumentParser, values: Mapping[str, Any],
                 source: str, folder: str | os.PathLike[str] = ".") -> dict[str, Any]:
    """Config keys as the parser's destinations with checked, converted values; paths
    relative to ``folder`` (the file's) as the command line would give them."""
    actions = _actions(parser)
    out: dict[str, Any] = {}
    for key, value in values.items():
        dest = key.replace("-", "_")
        if dest not in actions:
            raise FuraoError(f"{source}: unknown key {key!r} (keys are the long options of "
                             "'furao render' without the dashes)")
        try:
            out[dest] = _convert(actions[dest], value)
        except ValueError as exc:
            raise FuraoError(f"{source}: bad value for key {key!r}: {exc}") from None
    return _paths(out, _from_folder, Path(folder))


def _preset_defaults(parser: argparse.ArgumentParser, name: str) -> dict[str, Any]:
    actions = _actions(parser)
    fields = preset_fields(name)
    missing = [f for f in fields if f not in actions]
    if missing:
        raise FuraoError(f"preset {name!r} sets {', '.join(missing)}, which have no option")
    return fields


def layered_defaults(parser: argparse.ArgumentParser, config: str | None,
                     preset: str | None) -> dict[str, Any]:
    """The defaults a run starts from: the config file's preset, then its keys, then the
    ``--preset`` flag (explicit flags still override all of them)."""
    layer: dict[str, Any] = {}
    if config is not None:
        values = check_config(parser, read_config(config), str(config), Path(config).parent)
        if values.get("preset") is not None:
            layer.update(_preset_defaults(parser, values["preset"]))
        layer.update(values)
    if preset is not None:
        layer.update(_preset_defaults(parser, preset))
        layer["preset"] = preset
    return layer


def reparse(parser: argparse.ArgumentParser, command: argparse.ArgumentParser,
            argv: Sequence[str] | None, args: argparse.Namespace) -> argparse.Namespace:
    """Parse ``argv`` again with the config and preset layers as ``command``'s defaults. The
    result's ``layered`` holds those defaults (destination → value), so that a value can be
    told from a flag's."""
    if getattr(args, "config", None) is None and getattr(args, "preset", None) is None:
        args.layered = {}
        return args
    layer = layered_defaults(command, args.config, args.preset)
    command.set_defaults(**layer)
    result = parser.parse_args(argv)
    result.layered = layer
    return result


def effective_options(command: argparse.ArgumentParser,
                      args: argparse.Namespace) -> dict[str, Any]:
    """Every option of a parsed run as TOML-ready values (None left out), keyed as in a
    config file. With a ``preset``, every value equal to the preset's is left out (given by
    a flag or not), so that editing the file's ``preset`` line changes them; values that
    differ stay."""
    options: dict[str, Any] = {}
    for dest in _actions(command):
        value = getattr(args, dest, None)
        if value is None or dest in THIS_RUN_ONLY:
            continue
        if isinstance(value, tuple):
            value = list(value)
        elif isinstance(value, Length):  # "4.6875%", read back by the option's parser
            value = str(value)
        options[dest.replace("_", "-")] = value
    if options.get("preset") is not None:
        for dest, value in preset_fields(options["preset"]).items():
            key = dest.replace("_", "-")
            if options.get(key) == value:
                del options[key]
    return options


def save_config(path: str | os.PathLike[str], options: Mapping[str, Any]) -> Path:
    """Write ``options`` (paths as the command line gives them) as a TOML file, atomically,
    with the paths relative to the file's folder, as :func:`check_config` reads them."""
    try:
        import tomli_w
    except ImportError:
        raise FuraoError("--save-config needs the tomli-w package") from None
    options = _paths(dict(options), _to_folder, Path(path).parent)
    return write_bytes(path, tomli_w.dumps(options).encode("utf-8"))

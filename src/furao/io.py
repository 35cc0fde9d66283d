"""Image files: reading 8/16-bit and float images; writing whole output sets atomically.

Pillow reads PNG, JPEG and the other common formats (EXIF orientation applied); 16-bit
colour PNGs go through pypng (Pillow truncates them to 8 bits), TIFFs through tifffile (any
bit depth, float included) and OpenEXR files through OpenEXR. Every reader checks the pixel
count in the header against :func:`furao.resources.max_pixels` before decoding anything.

Float files (32-bit TIFF, EXR) are returned as float32 and are scene-linear light by the rule
:meth:`furao.HeightMap.from_image` applies; 8/16-bit files are sRGB-encoded.

Writing: :func:`write_output_set` writes a whole set of files (one render's outputs) so that
the folder holds either the previous set or the new one, never a mix (see its docstring);
:func:`atomic_path` makes single files atomic.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import struct
import tempfile
import threading
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import png
from PIL import Image, ImageOps, UnidentifiedImageError

from .resources import check_pixels
from .validation import FuraoError

try:  # POSIX advisory locks; without them (Windows) sets are still written whole, but
    import fcntl  # concurrent runs and stale-file cleanup are not coordinated
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
EXR_SIGNATURE = b"\x76\x2f\x31\x01"
#: PNG colour types with more than one sample per pixel (grey+alpha, RGB, RGBA).
_PNG_MULTI = {2: 3, 4: 2, 6: 4}
#: What every reader raises on a broken file.
_READ_ERRORS = (UnidentifiedImageError, OSError, png.Error, ValueError, SyntaxError,
                EOFError, KeyError, IndexError, TypeError, RuntimeError, struct.error)


def _png_header(head: bytes) -> tuple[int, int] | None:
    """(bit depth, colour type) of a PNG file's first 33 bytes, or None if not a PNG."""
    if len(head) < 33 or not head.startswith(PNG_SIGNATURE):
        return None
    return head[24], head[25]


def user_path(text: str) -> str:
    """A path as typed on the command line: ``~`` (or ``~user``) at its start is the home
    folder, also where the shell leaves it (``--outdir=~/out``); ``./~`` is a folder named
    ``~``."""
    return os.path.expanduser(text)


def path_arg(text: str) -> Path:
    """:func:`user_path` as a Path: the ``type=`` of the benchmark and maintainer scripts'
    path options. An empty name is refused (``Path("")`` would be the working folder)."""
    if text == "":
        import argparse

        raise argparse.ArgumentTypeError("an empty name: give a path")
    return Path(user_path(text))


def _as_path(path: object, what: str = "image path") -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise FuraoError(f"{what} must be a str or os.PathLike, got {type(path).__name__}")
    if str(path) == "":
        raise FuraoError(f"{what} is an empty name")
    return Path(path)


def _float_or_int(data: np.ndarray, p: Path) -> np.ndarray:
    """Keep uint8 / uint16; floats become float32 (float64 kept); refuse other sample types."""
    if data.dtype in (np.uint8, np.uint16):
        return np.ascontiguousarray(data)
    if data.dtype.kind == "f":
        return np.ascontiguousarray(data, dtype=np.float64 if data.dtype == np.float64
                                    else np.float32)
    raise FuraoError(f"cannot read image {p}: sample type {data.dtype} is not supported "
                     "(use 8/16-bit integer or float)")


#: EXIF orientation → (quarter turns counter-clockwise after an optional left-right flip).
_ORIENT = {1: (False, 0), 2: (True, 0), 3: (False, 2), 4: (True, 2), 5: (True, 1),
           6: (False, 3), 7: (True, 3), 8: (False, 1)}


def _orient(data: np.ndarray, orientation: int) -> np.ndarray:
    """Apply an EXIF/TIFF orientation tag to (H, W[, C]) pixels."""
    flip, turns = _ORIENT.get(int(orientation), (False, 0))
    if flip:
        data = data[:, ::-1]
    return np.ascontiguousarray(np.rot90(data, turns)) if turns or flip else data


def _read_tiff(p: Path, limit: int | None) -> np.ndarray:
    import tifffile

    with tifffile.TiffFile(p) as tif:
        page = tif.pages.first
        axes = page.axes
        shape = dict(zip(axes, page.shape, strict=True))
        check_pixels(f"image {p}", shape.get("Y", 1), shape.get("X", 1), limit)
        data = page.asarray()
        orientation = page.tags.get(274)
    if axes.startswith("S") and data.ndim == 3:
        data = np.moveaxis(data, 0, -1)
    data = np.squeeze(data) if data.ndim > 3 else data
    if orientation is not None:
        data = _orient(data, orientation.value)
    return _float_or_int(data, p)


def _read_exr(p: Path, limit: int | None) -> np.ndarray:
    try:
        import OpenEXR
    except ImportError:
        raise FuraoError(f"cannot read image {p}: reading OpenEXR files needs the OpenEXR "
                         "package (pip install OpenEXR)") from None

    with OpenEXR.File(str(p), header_only=True) as f:
        (x0, y0), (x1, y1) = f.header()["dataWindow"]
    check_pixels(f"image {p}", int(y1 - y0 + 1), int(x1 - x0 + 1), limit)
    with OpenEXR.File(str(p)) as f:
        channels = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    for key in ("RGBA", "RGB"):
        if key in channels:
            return _float_or_int(channels[key].astype(np.float32), p)
    picked = [channels[k] for k in ("R", "G", "B", "A") if k in channels]
    if len(picked) not in (3, 4):
        picked = [channels["Y"]] + ([channels["A"]] if "A" in channels else []) \
            if "Y" in channels else []
    if not picked:
        raise FuraoError(f"cannot read image {p}: no R, G, B or Y channels "
                         f"(found {', '.join(channels) or 'none'})")
    data = picked[0] if len(picked) == 1 else np.stack(picked, axis=-1)  # grey: (H, W)
    return _float_or_int(data.astype(np.float32), p)


def _read_png16(p: Path, limit: int | None) -> np.ndarray:
    with open(p, "rb") as f:
        reader = png.Reader(file=f)
        reader.preamble()
        check_pixels(f"image {p}", reader.height, reader.width, limit)
        width, height, rows, info = reader.asDirect()
        data = np.vstack([np.asarray(r, dtype=np.uint16) for r in rows])
    return data.reshape(height, width, info["planes"])


def _read_pillow(p: Path, limit: int | None) -> np.ndarray:
    im: Image.Image
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            im = Image.open(p)
        except Image.DecompressionBombError as exc:
            raise FuraoError(f"image {p} is too large to decode: {exc}") from None
    with im as opened:
        check_pixels(f"image {p}", opened.height, opened.width, limit)
        opened.load()
        im = ImageOps.exif_transpose(opened)
        if im.mode in ("I;16", "I;16B", "I;16L", "I"):
            return np.asarray(im, dtype=np.uint16) if im.mode != "I" else \
                np.clip(np.asarray(im), 0, 65535).astype(np.uint16)
        if im.mode == "F":
            return np.asarray(im, dtype=np.float32)
        if im.mode not in ("L", "LA", "RGB", "RGBA"):
            im = im.convert("RGBA" if "A" in im.getbands() or "transparency" in im.info
                            else "RGB")
        return np.asarray(im, dtype=np.uint8)


def read_image(path: str | os.PathLike[str], *, max_pixels: int | None = None) -> np.ndarray:
    """Read an image file as (H, W) or (H, W, C) uint8, uint16 or float32; C = 2 or 4 carry alpha.

    Palette and other modes are converted to RGB(A); EXIF orientation is applied. Raises
    :class:`FuraoError` for missing, unreadable, corrupt or too large (``max_pixels``,
    default :data:`furao.resources.DEFAULT_MAX_PIXELS`) files, before decoding the pixels.
    """
    p = _as_path(path)
    if p.is_dir():
        raise FuraoError(f"{p} is a folder, not an image file")
    if not p.is_file():
        raise FuraoError(f"image file not found: {p}")
    try:
        with open(p, "rb") as f:
            head = f.read(33)
        if not head:
            raise FuraoError(f"cannot read image {p}: the file is empty")
        header = _png_header(head)
        if header is not None:  # the IHDR size, before Pillow's own (larger) bomb limit
            width, height = struct.unpack(">II", head[16:24])
            check_pixels(f"image {p}", height, width, max_pixels)
        if header is not None and header[0] == 16 and header[1] in _PNG_MULTI:
            data = _read_png16(p, max_pixels)
        elif head.startswith(TIFF_SIGNATURES):
            data = _read_tiff(p, max_pixels)
        elif head.startswith(EXR_SIGNATURE):
            data = _read_exr(p, max_pixels)
        else:
            data = _read_pillow(p, max_pixels)
        if data.size == 0:
            raise FuraoError(f"cannot read image {p}: it has no pixels (shape {data.shape})")
        return data
    except FuraoError:
        raise
    except MemoryError:
        raise FuraoError(f"cannot read image {p}: out of memory while decoding") from None
    except _READ_ERRORS as exc:
        raise FuraoError(f"cannot read image {p}: {exc}") from None


def _check_writable(data: np.ndarray) -> None:
    """Refuse an empty image, and NaN or Inf in a float one (naming the first index)."""
    if data.size == 0:
        raise FuraoError(f"cannot write an empty image (shape {data.shape})")
    if data.dtype.kind == "f":
        bad = ~np.isfinite(data)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            raise FuraoError(f"cannot write an image with NaN or Inf values (first at "
                             f"{index}: {data[index]})")


def _unit_range(image: np.ndarray) -> np.ndarray:
    """Floats as they are; bool as 0 / 1; uint8 and uint16 as their full range (0 .. 255 or
    0 .. 65535 is 0 .. 1, float64); other integer types, complex and objects refused."""
    if image.dtype.kind not in "fbui":
        raise FuraoError(f"cannot write a {image.dtype} image: give floats in [0, 1], bool, "
                         "uint8 or uint16")
    if image.dtype.kind == "b":
        return image.astype(np.float64)
    if image.dtype.kind not in "ui":
        return image
    if image.dtype not in (np.uint8, np.uint16):
        raise FuraoError(f"cannot write a {image.dtype} image: integer images must be uint8 "
                         "or uint16 (or give floats in [0, 1])")
    return image.astype(np.float64) / (255.0 if image.dtype == np.uint8 else 65535.0)


def is_png_bits(bits: object) -> bool:
    """Whether ``bits`` is a PNG bit depth furao writes: the integer 8 or 16."""
    return not isinstance(bits, bool) and isinstance(bits, (int, np.integer)) and \
        bits in (8, 16)


def quantize(image: np.ndarray, bits: int) -> np.ndarray:
    """Float [0, 1] → uint8 (bits = 8) or uint16 (bits = 16), rounded; clips out-of-range;
    refuses NaN, Inf and empty images. uint8 and uint16 images are taken as their full range
    (0 .. 255 or 0 .. 65535 is 0 .. 1) and rescaled to ``bits``, bool as 0 / 1; other
    integer types are refused."""
    if not is_png_bits(bits):
        raise FuraoError(f"bits = {bits!r} is out of range: must be 8 or 16")
    top = 255 if bits == 8 else 65535
    if image.dtype == (np.uint8 if bits == 8 else np.uint16):
        _check_writable(image)
        return image.copy()
    image = _unit_range(image)  # the dtype first: a complex NaN is not a float NaN
    _check_writable(image)
    scaled = np.rint(np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0) * top)
    return scaled.astype(np.uint8 if bits == 8 else np.uint16)


def _umask() -> int:
    """This process's umask, read without changing it where /proc allows."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _file_mode() -> int:
    """The mode a plainly created file gets: 0666 less the umask."""
    return 0o666 & ~_umask()


def _lock(fd: int) -> None:
    """Wait for an exclusive lock on ``fd`` (released when the process dies)."""
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_EX)


def _try_lock(fd: int) -> bool:
    """Take an exclusive lock on ``fd`` without waiting; False if another process holds it."""
    if fcntl is None:  # pragma: no cover - not POSIX: never treat a temporary as stale
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


class WriteFailed(FuraoError):
    """A file could not be written: "cannot write PATH: REASON" (``reason`` alone kept, so
    that an output set names the file by its name in the set, not its temporary path)."""

    def __init__(self, target: Path, reason: str) -> None:
        super().__init__(f"cannot write {target}: {reason}")
        self.target, self.reason = target, reason

    def __reduce__(self) -> tuple[type[WriteFailed], tuple[Path, str]]:
        return (type(self), (self.target, self.reason))  # across processes, as raised


#: Reasons a write fails for want of room: every later write to that storage fails too.
STORAGE_FULL: dict[int, str] = {errno.ENOSPC: "no space left on the device",
                                errno.EDQUOT: "the disk quota is exceeded"}


class StorageFull(FuraoError):
    """An output set could not be written because its storage is full (or over quota)."""


def _reason(exc: OSError) -> str:
    return STORAGE_FULL.get(exc.errno or 0) or exc.strerror or str(exc)


def _folder_reason(folder: Path, exc: OSError) -> str:
    """Why ``folder`` could not be made or written: "NAME is not a folder" where a file
    stands at it or above it (mkdir says only "File exists"), else the error's reason."""
    probe = folder
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return f"{probe} is not a folder"
    return _reason(exc)


def _write_error(message: str, reason: str) -> FuraoError:
    """``message`` as a :class:`StorageFull` where ``reason`` says the storage is full."""
    return (StorageFull if reason in STORAGE_FULL.values() else FuraoError)(message)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    The file gets the umask's permissions; while it is written its owner holds a lock on it,
    so :func:`clean_stale` removes it only once that process has died.
    """
    target = _as_path(path, "output path")
    if target.is_dir():
        raise WriteFailed(target, "it is a folder")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    except OSError as exc:
        raise WriteFailed(target, _folder_reason(target.parent, exc)) from None
    try:
        _lock(fd)
        yield Path(tmp)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, target)
    except OSError as exc:  # named by the file asked for, not its temporary
        raise WriteFailed(target, _reason(exc)) from None
    finally:
        os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_png(path: str | os.PathLike[str], image: np.ndarray, bits: int = 8) -> Path:
    """Write a float [0, 1], uint8 or uint16 (H, W) / (H, W, C) image as an 8- or 16-bit PNG
    (see :func:`quantize`)."""
    data = quantize(np.asarray(image), bits)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim not in (2, 3) or (data.ndim == 3 and data.shape[2] not in (2, 3, 4)):
        raise FuraoError(f"cannot write an image of shape {data.shape} as PNG")
    target = _as_path(path, "output path")
    with atomic_path(target) as tmp:
        if bits == 16 and data.ndim == 3:
            planes = data.shape[2]
            mode = {2: "LA", 3: "RGB", 4: "RGBA"}[planes] + ";16"
            png.from_array(data.reshape(data.shape[0], -1), mode).save(str(tmp))
        else:
            Image.fromarray(data).save(tmp, format="PNG")
    return target


def png_writer(image: np.ndarray, bits: int = 8) -> Callable[[Path], None]:
    """A writer for :func:`write_output_set`: ``image`` as an 8- or 16-bit PNG."""
    def write(path: Path) -> None:
        write_png(path, image, bits=bits)
    return write


def write_bytes(path: str | os.PathLike[str], payload: bytes) -> Path:
    """Write ``payload`` to ``path`` atomically."""
    target = _as_path(path, "output path")
    with atomic_path(target) as tmp:
        tmp.write_bytes(payload)
    return target


# -- map files: 8/16-bit PNG, 32-bit float EXR and TIFF --------------------------------------

#: File formats a map can be written in, by file extension.
MAP_FORMATS: dict[str, str] = {".png": "png", ".exr": "exr", ".tif": "tiff", ".tiff": "tiff"}


def map_format(path: str | os.PathLike[str]) -> str:
    """"png", "exr" or "tiff" from a file name's extension; raises for any other."""
    suffix = Path(path).suffix.lower()
    if suffix not in MAP_FORMATS:
        raise FuraoError(f"cannot write {Path(path).name}: use a .png, .exr, .tif or .tiff name")
    return MAP_FORMATS[suffix]


def _float_planes(image: np.ndarray) -> np.ndarray:
    data = np.asarray(_unit_range(np.asarray(image)), dtype=np.float32)
    _check_writable(data)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim not in (2, 3) or (data.ndim == 3 and data.shape[2] not in (3, 4)):
        raise FuraoError(f"cannot write an image of shape {data.shape} as a float map")
    return np.ascontiguousarray(data)


def require_writer(fmt: str) -> None:
    """Raise a one-line :class:`FuraoError` if the package that writes ``fmt`` ("png", "exr",
    "tiff") is not installed here (checked before computing)."""
    if fmt == "exr":
        try:
            import OpenEXR  # noqa: F401
        except ImportError:
            raise FuraoError("EXR output needs the OpenEXR package: pip install "
                             "'furao[exr]'") from None


def write_exr(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write (H, W), (H, W, 3) or (H, W, 4) values as a 32-bit float OpenEXR file (Y, RGB or
    RGBA channels, ZIP compression), atomically."""
    require_writer("exr")
    import OpenEXR

    data = _float_planes(image)
    name = "Y" if data.ndim == 2 else ("RGB" if data.shape[2] == 3 else "RGBA")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    target = _as_path(path, "output path")
    with atomic_path(target) as tmp, OpenEXR.File(header, {name: data}) as exr:
        exr.write(str(tmp))
    return target


def write_tiff(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write (H, W), (H, W, 3) or (H, W, 4) values as a 32-bit float TIFF (zlib), atomically."""
    import tifffile

    data = _float_planes(image)
    photometric = "minisblack" if data.ndim == 2 else "rgb"
    alpha = data.ndim == 3 and data.shape[2] == 4
    extra: dict[str, Any] = {"extrasamples": ["unassalpha"]} if alpha else {}
    target = _as_path(path, "output path")
    with atomic_path(target) as tmp:
        tifffile.imwrite(tmp, data, photometric=photometric, compression="zlib", **extra)
    return target


def write_map(path: str | os.PathLike[str], image: np.ndarray, bits: int = 8,
              fmt: str | None = None) -> Path:
    """Write a float [0, 1] map as PNG with ``bits`` (8 or 16) per channel, or EXR or TIFF as
    32-bit float (``bits`` ignored), atomically; ``fmt`` defaults to the extension's format."""
    fmt = map_format(path) if fmt is None else fmt
    if fmt not in MAP_FORMATS.values():
        raise FuraoError(f"write_map: fmt = {fmt!r} is not a map format: use 'png', 'exr' or "
                         "'tiff' (or None: from the name)")
    if fmt == "png":
        return write_png(path, image, bits=bits)
    return write_exr(path, image) if fmt == "exr" else write_tiff(path, image)


def read_float_map(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a float EXR or TIFF map back as float32 (H, W) or (H, W, C)."""
    p = Path(path)
    if map_format(p) == "tiff":
        import tifffile

        return np.asarray(tifffile.imread(p), dtype=np.float32)
    import OpenEXR

    with OpenEXR.File(str(p)) as exr:
        channels = exr.channels()
        name = next(iter(channels))
        return np.asarray(channels[name].pixels, dtype=np.float32)


# -- whole output sets --------------------------------------------------------------------

#: Temporary set folders inside the output folder: ``.furao-set-XXXXXXXX``.
SET_PREFIX = ".furao-set-"
#: Inside a set folder: held locked by its writer while it lives; the commit journal.
OWNER_NAME, JOURNAL_NAME = ".owner", ".commit.json"
#: Test hook: ``POINT:DIR`` pauses the writer at POINT (``before-write``, ``written:KEY``,
#: ``before-commit``, ``renamed:KEY``, ``undo``) until DIR/go is opened; it first opens
#: DIR/reached.
PAUSE_ENV = "FURAO_TEST_PAUSE_WRITE"


def check_outdir(outdir: object) -> Path:
    """Check an output folder before any computing: a non-empty name, a folder (or creatable
    as one) that this process can write. Returns it as a Path; creates nothing."""
    root = _as_path(outdir, "output folder")
    if root.exists() and not root.is_dir():
        raise FuraoError(f"output folder {root} exists and is not a folder")
    probe = root
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise FuraoError(f"output folder {root} cannot be made: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        why = "a read-only file system" if _read_only(probe) else "permission denied"
        raise FuraoError(f"output folder {root} is not writable ({probe}: {why})")
    return root


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):  # no statvfs (Windows)
        return False


def check_file_target(path: object, what: str = "output file") -> Path:
    """Check a file to be written before any computing: not a folder, in a folder that can
    be made and written (see :func:`check_outdir`). Returns it as a Path; creates nothing."""
    target = _as_path(path, what)
    if target.is_dir():
        raise FuraoError(f"{what} {target} is a folder: give a file name")
    try:
        check_outdir(target.absolute().parent)
    except FuraoError as exc:
        raise FuraoError(f"{what} {target} cannot be written: {exc}") from None
    return target


def check_set_name(key: object) -> str:
    """Refuse a name an output set cannot hold: absolute, with more than one sub-folder,
    ``..`` / ``.`` or the sets' own reserved prefix."""
    parts = Path(key).parts if isinstance(key, str) else ()
    if any(part in ("..", ".") for part in parts):
        raise FuraoError(f"output file name {key!r} must stay in the output folder: no '..' "
                         "or '.' in it")
    if (not parts or len(parts) > 2 or Path(str(key)).is_absolute()
            or any(part.startswith(SET_PREFIX) for part in parts)):
        raise FuraoError(f"output file name {key!r} must be a relative name with at most "
                         "one sub-folder")
    return str(key)


def _check_keys(files: Mapping[str, object]) -> list[str]:
    if not isinstance(files, Mapping) or not files:
        raise FuraoError("files must be a non-empty mapping of file name → writer")
    keys = []
    for key, writer in files.items():
        check_set_name(key)
        if not callable(writer):
            raise FuraoError(f"the writer of {key!r} is not callable")
        keys.append(key)
    return keys


def _pause(point: str) -> None:
    """The test hook (see :data:`PAUSE_ENV`): block at ``point`` until released."""
    spec = os.environ.get(PAUSE_ENV)
    if not spec or spec.rsplit(":", 1)[0] != point:
        return
    folder = Path(spec.rsplit(":", 1)[1])
    with open(folder / "reached", "w") as f:
        f.write(point)
    with open(folder / "go") as f:
        f.read()


def _fsync(path: Path) -> None:
    """Flush a file to disk (its errors are write errors)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(path: Path) -> None:
    """Flush a folder's entries where the platform and file system can (best effort)."""
    with contextlib.suppress(OSError):
        _fsync(path)


def _roll_forward(root: Path, folder: Path) -> None:
    """Finish an interrupted commit from its journal: move every file it names that is still
    here; or, where the journal says a failed commit was being undone ("undo"), finish
    putting the old files back."""
    journal = json.loads((folder / JOURNAL_NAME).read_text())
    if "undo" in journal:
        _put_back(root, folder, journal["undo"])
        return
    for key in journal["files"]:
        src = folder / key
        if src.exists():
            (root / key).parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, root / key)


def clean_stale(root: Path) -> None:
    """Under the folder lock: finish or remove what runs that died left in ``root``.

    A set folder whose writer is gone is rolled forward if its journal is complete (it died
    while moving files into place) and removed otherwise; ``.NAME.XXXX.part`` files whose
    writer is gone are removed. Live writers hold their locks, so they are never touched.
    """
    for entry in list(root.iterdir()):
        if entry.name.startswith(SET_PREFIX) and entry.is_dir():
            owner = entry / OWNER_NAME
            try:
                fd = os.open(owner, os.O_RDWR)
            except FileNotFoundError:
                fd = None  # died between creating the folder and its lock: never committed
            try:
                if fd is not None and not _try_lock(fd):
                    continue
                if (entry / JOURNAL_NAME).exists():
                    _roll_forward(root, entry)
                shutil.rmtree(entry, ignore_errors=True)
            finally:
                if fd is not None:
                    os.close(fd)
        elif entry.name.startswith(".") and entry.name.endswith(".part") and entry.is_file():
            try:
                fd = os.open(entry, os.O_RDWR)
            except FileNotFoundError:
                continue
            try:
                if _try_lock(fd):
                    entry.unlink(missing_ok=True)
            finally:
                os.close(fd)


def recover(outdir: str | os.PathLike[str]) -> None:
    """Finish or remove, under the folder lock, what killed runs left in ``outdir``.

    :func:`write_output_set` does this first on every call; readers that must not see an
    interrupted commit call it before reading.
    """
    root = _as_path(outdir, "output folder")
    if root.is_dir():
        with _folder_lock(root):
            clean_stale(root)


@contextlib.contextmanager
def _folder_lock(root: Path, *, make: bool = False) -> Iterator[None]:
    """Hold the lock on folder ``root`` (made first with ``make``).

    The lock is on the folder itself: no file to leave behind, and no window in which two
    runs could lock two different lock files. With ``make``, a folder that a failed set
    removed again (empty, under this lock) between its making and its locking is made anew.
    """
    for _ in range(64):
        try:
            if make:
                root.mkdir(parents=True, exist_ok=True)
            fd = os.open(root, os.O_RDONLY)
        except FileNotFoundError:
            if not make:
                raise
            continue
        try:
            _lock(fd)
            try:
                here = os.path.samestat(os.fstat(fd), os.stat(root))
            except FileNotFoundError:
                here = False
            if here or not make:
                yield
                return
        finally:
            os.close(fd)
    raise FileNotFoundError(errno.ENOENT, "the folder was removed while it was being locked",
                            str(root))


_DEFERRED = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP")
                  if hasattr(signal, name))


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold back SIGTERM/SIGINT/SIGHUP until the block ends, then deliver them.

    In the main thread the handlers are swapped for one that records the signal (a process
    signal may land on any thread, so masking one thread would not hold it back); elsewhere
    Python cannot handle signals at all and nothing is held.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def record(signum: int, frame: object) -> None:
        caught.append(signum)

    previous = {sig: signal.signal(sig, record) for sig in _DEFERRED}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)


def _keep_replaced(root: Path, folder: Path, keys: list[str]) -> dict[str, Path | None]:
    """Before a commit: a hard link (a copy where links are refused) of each file the set
    replaces, in ``folder``'s own sub-folder, so that a rename failing part-way can put the
    old files back. Maps each key to its kept file, None where the target is new; a target
    that can be neither linked nor read is left out (it cannot be put back)."""
    kept: dict[str, Path | None] = {}
    store = folder / f"{SET_PREFIX}replaced"
    for key in keys:
        target = root / key
        if not (target.exists() or target.is_symlink()):
            kept[key] = None
            continue
        backup = store / key
        try:
            backup.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(target, backup, follow_symlinks=False)
            except OSError:  # no hard links here, or an immutable target: copy it
                shutil.copy2(target, backup, follow_symlinks=False)
        except OSError:
            continue
        kept[key] = backup
    return kept


def _put_back(root: Path, folder: Path, undo: dict[str, str]) -> bool:
    """Undo renames of a failed commit: each key of ``undo`` gets its kept old file back
    ("kept": from ``folder``'s store) or is removed ("new": the old set had none); "lost"
    ones (no copy could be kept) stay new. Idempotent, so that an interrupted undo can be
    finished from its journal. False where a file could not be put back."""
    whole = True
    store = folder / f"{SET_PREFIX}replaced"
    for key, how in undo.items():
        try:
            if how == "new":
                (root / key).unlink(missing_ok=True)
            elif how == "kept" and os.path.lexists(store / key):
                os.replace(store / key, root / key)
            elif how != "kept":
                whole = False
        except OSError:
            whole = False
    return whole


def _write_journal(folder: Path, content: dict[str, Any]) -> None:
    journal = folder / JOURNAL_NAME
    with open(journal.with_suffix(".tmp"), "w") as f:
        json.dump(content, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(journal.with_suffix(".tmp"), journal)
    _fsync_folder(folder)


def _commit(root: Path, folder: Path, keys: list[str], replaces: Sequence[str]) -> list[Path]:
    """Journal the set, then move every file into place with termination signals held; then
    remove the files that match ``replaces`` and are not in the set. A rename that fails
    (a target another user owns in a shared folder, say) puts the files already moved back
    (journalled, so that a kill meanwhile is finished by :func:`clean_stale`) and raises
    :class:`FuraoError`; the sub-folders it made are removed again. Runs under the folder
    lock."""
    for key in keys:  # everything that could stop a rename, refused before the first one
        if (root / key).is_dir():
            raise FuraoError(f"cannot write {key} in {root}: a folder of that name is there")
        parent = (root / key).parent
        if parent != root and (parent.exists() or parent.is_symlink()) and not parent.is_dir():
            raise FuraoError(f"cannot write {key} in {root}: {parent.name} is there and is "
                             "not a folder")
    made: list[Path] = []
    try:
        try:
            for key in keys:
                parent = (root / key).parent
                if not parent.exists():
                    parent.mkdir(parents=True, exist_ok=True)
                    made.append(parent)
        except OSError as exc:
            raise _write_error(f"cannot make the sub-folders of the set in {root}: "
                               f"{_reason(exc)}; the folder was left as it was",
                               _reason(exc)) from None
        kept = _keep_replaced(root, folder, keys)
        order = [k for k in keys if k in kept] + [k for k in keys if k not in kept]
        try:
            _write_journal(folder, {"files": order})
        except OSError as exc:
            raise _write_error(f"cannot write the set's journal in {root}: {_reason(exc)}; "
                               "the folder was left as it was", _reason(exc)) from None
        with _signals_held():
            renamed: list[str] = []
            try:
                for key in order:
                    os.replace(folder / key, root / key)
                    renamed.append(key)
                    _pause(f"renamed:{key}")
            except OSError as exc:
                failed = order[len(renamed)]
                undo = {k: "lost" if k not in kept else "new" if kept[k] is None else "kept"
                        for k in reversed(renamed)}
                _write_journal(folder, {"files": order, "undo": undo})
                _pause("undo")
                whole = _put_back(root, folder, undo)
                _fsync_folder(root)
                (folder / JOURNAL_NAME).unlink()
                reason = _reason(exc)
                if exc.errno in (errno.EPERM, errno.EACCES) and (root / failed).exists():
                    reason += " (the file there cannot be replaced)"
                raise _write_error(
                    f"cannot write {failed} in {root}: {reason}; " +
                    ("the folder was left as it was" if whole else
                     "the files already moved could not all be put back"), _reason(exc)) from None
            _fsync_folder(root)
            (folder / JOURNAL_NAME).unlink()
    except BaseException:
        _remove_empty(made)  # still under the lock: no other commit is using them
        raise
    kept_names = set(keys)
    for pattern in replaces:
        for stale in root.glob(pattern):
            if stale.is_file() and stale.relative_to(root).as_posix() not in kept_names:
                with contextlib.suppress(FileNotFoundError):
                    stale.unlink()
    return [root / key for key in keys]


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders a failed set made, deepest first, where still empty."""
    for path in sorted(set(folders), key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            path.rmdir()


def _remove_made_root(root: Path, made: list[Path]) -> None:
    """After a failed set: the output folder (and parents) it made, if still empty, under
    the folder's lock, so that a writer locking it meanwhile makes it anew."""
    if not made:
        return
    with contextlib.suppress(OSError), _folder_lock(root):
        _remove_empty([p for p in made if p == root])
    _remove_empty([p for p in made if p != root])


def write_output_set(outdir: str | os.PathLike[str],
                     files: Mapping[str, Callable[[Path], object]], *,
                     replaces: Sequence[str] = ()) -> list[Path]:
    """Write a whole set of files into ``outdir``: all of them, or none.

    ``files`` maps names relative to ``outdir`` (at most one sub-folder, e.g. ``"fur/ao.png"``)
    to callables that write their file to the temporary path they are given. Every file is
    first written into a private set folder inside ``outdir`` (``.furao-set-*``, same file
    system); then, holding a lock on ``outdir`` itself, a journal naming the set is written and
    the files are renamed into place, with SIGTERM/SIGINT/SIGHUP held until the last rename
    (main thread).

    So: a failed write (full disk, a writer's error) raises :class:`FuraoError` naming the
    file and leaves the folder as it was; commits into one folder never interleave, so
    concurrent runs end with one run's complete set (the last to commit); a run killed
    before its commit leaves the previous set, one killed (SIGKILL) during the renames leaves
    a journal that the next write into the folder (or :func:`clean_stale`) completes before
    anything else. Files get the umask's permissions. Other files in the folder (other
    sets, e.g. ``{stem}_{map}.png`` of a batch) are never touched, except those matching a
    glob pattern of ``replaces`` (relative to ``outdir``, e.g. ``"frames/frame_*.png"``),
    which the set replaces as a whole: they are removed once the set is in place. Returns the
    final paths.
    """
    keys = _check_keys(files)
    root = check_outdir(outdir)
    made = [p for p in (root, *root.parents) if not p.exists()]  # removed again on failure
    try:
        with _folder_lock(root, make=True):
            clean_stale(root)
            folder = Path(tempfile.mkdtemp(prefix=SET_PREFIX, dir=root))
            owner = os.open(folder / OWNER_NAME, os.O_RDWR | os.O_CREAT, 0o600)
            _lock(owner)
    except OSError as exc:
        _remove_made_root(root, made)
        raise _write_error(f"cannot write into output folder {root}: {_reason(exc)}",
                           _reason(exc)) from None
    done = False
    try:
        _pause("before-write")
        for key in keys:
            tmp = folder / key
            try:
                tmp.parent.mkdir(parents=True, exist_ok=True)
                files[key](tmp)
                written = tmp.is_file()
                if written:
                    _fsync(tmp)
            except (OSError, WriteFailed) as exc:
                reason = exc.reason if isinstance(exc, WriteFailed) else _reason(exc)
                raise _write_error(f"cannot write {key} in {root}: {reason}; the folder was "
                                   "left as it was", reason) from None
            except Exception as exc:  # noqa: BLE001 - a writer's own error, named with its file
                reason = str(exc) or type(exc).__name__
                raise FuraoError(f"cannot write {key} in {root}: {reason}; the folder was "
                                 "left as it was") from exc
            if not written:
                raise FuraoError(f"the writer of {key} wrote no file")
            _pause(f"written:{key}")
        _pause("before-commit")
        with _folder_lock(root):
            paths = _commit(root, folder, keys, replaces)
        done = True
        return paths
    finally:
        if (folder / JOURNAL_NAME).exists():  # stopped after the renames: finish the set
            with contextlib.suppress(OSError):
                _roll_forward(root, folder)
        shutil.rmtree(folder, ignore_errors=True)
        if not done:
            _remove_made_root(root, made)
        os.close(owner)

"""Image files: reading 8/16-bit PNG, JPEG and other Pillow formats; atomic PNG writing.

Pillow reads and writes everything except 16-bit colour PNGs, which it truncates to 8 bits;
those go through pypng (pure Python), so a 16-bit RGB(A) photo keeps its precision.
Every write goes to a temporary file in the target folder and is renamed into place, so a
failed run never leaves a partial file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import png
from PIL import Image, UnidentifiedImageError

from .validation import FuraoError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG colour types with more than one sample per pixel (grey+alpha, RGB, RGBA).
_PNG_MULTI = {2: 3, 4: 2, 6: 4}


def _png_header(path: Path) -> tuple[int, int] | None:
    """(bit depth, colour type) of a PNG file, or None if it is not a PNG."""
    with open(path, "rb") as f:
        head = f.read(33)
    if len(head) < 33 or not head.startswith(PNG_SIGNATURE):
        return None
    return head[24], head[25]


def read_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file as uint8 or uint16 (H, W) or (H, W, C); C = 2 or 4 carry alpha.

    Palette and other modes are converted to RGB(A); raises :class:`FuraoError` for missing,
    unreadable or corrupt files.
    """
    p = Path(path)
    if not p.is_file():
        raise FuraoError(f"image file not found: {p}")
    try:
        header = _png_header(p)
        if header is not None and header[0] == 16 and header[1] in _PNG_MULTI:
            width, height, rows, info = png.Reader(filename=str(p)).asDirect()
            data = np.vstack([np.asarray(r, dtype=np.uint16) for r in rows])
            return data.reshape(height, width, info["planes"])
        with Image.open(p) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                return np.asarray(im, dtype=np.uint16) if im.mode != "I" else \
                    np.clip(np.asarray(im), 0, 65535).astype(np.uint16)
            if im.mode not in ("L", "LA", "RGB", "RGBA"):
                im = im.convert("RGBA" if "A" in im.getbands() or "transparency" in im.info
                                else "RGB")
            return np.asarray(im, dtype=np.uint8)
    except (UnidentifiedImageError, OSError, png.Error, ValueError, SyntaxError) as exc:
        raise FuraoError(f"cannot read image {p}: {exc}") from None


def quantize(image: np.ndarray, bits: int) -> np.ndarray:
    """Float [0, 1] → uint8 (bits = 8) or uint16 (bits = 16), rounded; clips out-of-range."""
    if bits not in (8, 16):
        raise FuraoError(f"bits = {bits!r} is out of range: must be 8 or 16")
    top = 255 if bits == 8 else 65535
    if image.dtype.kind in "ui":
        return image.astype(np.uint8 if bits == 8 else np.uint16)
    scaled = np.rint(np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0) * top)
    return scaled.astype(np.uint8 if bits == 8 else np.uint16)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_png(path: str | os.PathLike[str], image: np.ndarray, bits: int = 8) -> Path:
    """Write a float [0, 1] or integer (H, W) / (H, W, C) image as an 8- or 16-bit PNG."""
    data = quantize(np.asarray(image), bits)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim not in (2, 3) or (data.ndim == 3 and data.shape[2] not in (2, 3, 4)):
        raise FuraoError(f"cannot write an image of shape {data.shape} as PNG")
    target = Path(path)
    with atomic_path(target) as tmp:
        if bits == 16 and data.ndim == 3:
            planes = data.shape[2]
            mode = {2: "LA", 3: "RGB", 4: "RGBA"}[planes] + ";16"
            png.from_array(data.reshape(data.shape[0], -1), mode).save(str(tmp))
        else:
            Image.fromarray(data).save(tmp, format="PNG")
    return target


def write_bytes(path: str | os.PathLike[str], payload: bytes) -> Path:
    """Write ``payload`` to ``path`` atomically."""
    target = Path(path)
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
    data = np.asarray(image, dtype=np.float32)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim not in (2, 3) or (data.ndim == 3 and data.shape[2] not in (3, 4)):
        raise FuraoError(f"cannot write an image of shape {data.shape} as a float map")
    return np.ascontiguousarray(data)


def write_exr(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write (H, W), (H, W, 3) or (H, W, 4) values as a 32-bit float OpenEXR file (Y, RGB or
    RGBA channels, ZIP compression), atomically."""
    try:
        import OpenEXR
    except ImportError:
        raise FuraoError("EXR output needs the OpenEXR package: pip install 'furao[exr]'") \
            from None
    data = _float_planes(image)
    name = "Y" if data.ndim == 2 else ("RGB" if data.shape[2] == 3 else "RGBA")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    target = Path(path)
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
    target = Path(path)
    with atomic_path(target) as tmp:
        tifffile.imwrite(tmp, data, photometric=photometric, compression="zlib", **extra)
    return target


def write_map(path: str | os.PathLike[str], image: np.ndarray, bits: int = 8,
              fmt: str | None = None) -> Path:
    """Write a float [0, 1] map as PNG with ``bits`` (8 or 16) per channel, or EXR or TIFF as
    32-bit float (``bits`` ignored), atomically; ``fmt`` defaults to the extension's format."""
    fmt = map_format(path) if fmt is None else fmt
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


def write_output_set(outdir: str | os.PathLike[str],
                     files: Mapping[str, Callable[[Path], None]]) -> list[Path]:
    """Write every file of one output set under ``outdir``: each callable writes its file to
    the temporary path it is given, which is renamed into place on success.

    Keys are file names relative to ``outdir`` (they may name sub-folders, "stem/ao.png").
    Returns the written paths, in the order of ``files``.
    """
    root = Path(outdir)
    written = []
    for name, write in files.items():
        target = root / name
        with atomic_path(target) as tmp:
            write(tmp)
        written.append(target)
    return written

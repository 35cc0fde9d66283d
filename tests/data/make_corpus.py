"""Make the hostile-input corpus in tests/data/corpus (small files; run from anywhere).

    python tests/data/make_corpus.py

Every file is deterministic. tests/test_faults.py lists what each must give: a correct
result (checked against an independent reference) or a one-line error naming the cause.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import png
import tifffile
from PIL import Image

OUT = Path(__file__).resolve().parent / "corpus"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def png_header_only(width: int, height: int, depth: int, colour: int,
                    extra: bytes = b"") -> bytes:
    """A PNG whose IHDR claims ``width`` × ``height`` and whose IDAT holds one row."""
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    planes = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour]
    row = b"\0" + b"\0" * max(1, width * planes * depth // 8)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + extra
            + _chunk(b"IDAT", zlib.compress(row, 9)) + _chunk(b"IEND", b""))


def fur_rgb(h: int = 24, w: int = 32) -> np.ndarray:
    """A deterministic textured uint8 RGB picture, not symmetric under any flip or turn."""
    y, x = np.mgrid[0:h, 0:w]
    r = (128 + 100 * np.sin(x / 3.0 + y / 7.0)).astype(np.uint8)
    g = (128 + 90 * np.cos(y / 4.0)).astype(np.uint8)
    b = ((x * 7 + y * 3) % 256).astype(np.uint8)
    img = np.stack([r, g, b], axis=-1)
    img[:4, :6] = (255, 0, 0)  # a red corner marks the top left
    return img


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.iterdir():
        old.unlink()
    rgb = fur_rgb()
    Image.fromarray(rgb).save(OUT / "fur.png")
    whole = (OUT / "fur.png").read_bytes()
    (OUT / "truncated.png").write_bytes(whole[: len(whole) // 2])
    Image.fromarray(rgb).save(OUT / "fur.jpg", quality=90)
    jpg = (OUT / "fur.jpg").read_bytes()
    (OUT / "truncated.jpg").write_bytes(jpg[: len(jpg) // 3])
    (OUT / "empty.png").write_bytes(b"")
    (OUT / "text.png").write_text("this is not an image\n")
    # decompression bombs: headers that claim far more pixels than any limit
    (OUT / "bomb_rgb8.png").write_bytes(png_header_only(100_000, 100_000, 8, 2))
    (OUT / "bomb_rgb16.png").write_bytes(png_header_only(20_000, 20_000, 16, 2))
    (OUT / "bomb_grey16.png").write_bytes(png_header_only(100_000, 100_000, 16, 0))
    plte = _chunk(b"PLTE", bytes(range(48)))
    (OUT / "bomb_palette.png").write_bytes(png_header_only(100_000, 100_000, 8, 3, plte))
    tifffile.imwrite(OUT / "bomb.tif", np.zeros((8, 8), np.uint8))
    with tifffile.TiffFile(OUT / "bomb.tif", mode="r+b") as tif:
        tif.pages.first.tags["ImageWidth"].overwrite(100_000)
        tif.pages.first.tags["ImageLength"].overwrite(100_000)
    # odd modes
    Image.fromarray(rgb).convert("1").save(OUT / "mode_1bit.png")
    Image.fromarray(rgb).convert("CMYK").save(OUT / "mode_cmyk.jpg", quality=95)
    pal = Image.fromarray(rgb).convert("P")
    pal.info["transparency"] = 0
    pal.save(OUT / "mode_palette_transparent.png", transparency=0)
    Image.fromarray(rgb[..., 0]).convert("LA").save(OUT / "mode_la.png")
    grey16 = (np.arange(24 * 32, dtype=np.uint32).reshape(24, 32) * 85).astype(np.uint16)
    png.from_array(grey16, "L;16").save(str(OUT / "grey16.png"))
    la16 = np.dstack([grey16, np.full_like(grey16, 65535)])
    png.from_array(la16.reshape(24, -1), "LA;16").save(str(OUT / "la16.png"))
    # float images: linear light, with known values
    linear = (np.linspace(0.0, 1.0, 24 * 32 * 3).reshape(24, 32, 3) ** 2.2).astype(np.float32)
    tifffile.imwrite(OUT / "float32_rgb.tif", linear)
    tifffile.imwrite(OUT / "float32_grey.tif", linear[..., 1])
    tifffile.imwrite(OUT / "float32_hdr.tif", linear * 40.0)
    bad = linear.copy()
    bad[3, 5, 1] = np.nan
    tifffile.imwrite(OUT / "float32_nan.tif", bad)
    bad[3, 5, 1] = np.inf
    tifffile.imwrite(OUT / "float32_inf.tif", bad)
    huge = linear.astype(np.float64)
    huge[7, 2, 0] = 1e39
    tifffile.imwrite(OUT / "float64_overflow.tif", huge)
    tifffile.imwrite(OUT / "uint32.tif", np.zeros((8, 8), np.uint32))
    try:
        import OpenEXR

        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, {"RGB": linear}).write(str(OUT / "float_rgb.exr"))
    except ImportError:
        pass
    # EXIF orientation 6 (display = the stored pixels turned 90° clockwise)
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.fromarray(rgb).save(OUT / "exif6.png", exif=exif.tobytes())
    Image.fromarray(rgb).save(OUT / "exif6.jpg", quality=95, exif=exif.tobytes())
    # alpha holes: the same cut-out with white and with black hidden RGB
    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    rgba[6:16, 10:22, 3] = 0
    for name, hidden in (("alpha_hole_white.png", 255), ("alpha_hole_black.png", 0)):
        img = rgba.copy()
        img[rgba[..., 3] == 0, :3] = hidden
        Image.fromarray(img).save(OUT / name)
    total = sum(p.stat().st_size for p in OUT.iterdir())
    print(f"{len(list(OUT.iterdir()))} files, {total / 1024:.1f} KiB in {OUT}")


if __name__ == "__main__":
    main()

"""Image files: 8/16-bit PNG, JPEG, grey, RGBA; atomic writes; bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import furao
from furao.io import read_image, write_map, write_png


def test_png_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    cases = {
        "grey8": rng.integers(0, 256, (5, 7), dtype=np.uint8),
        "grey16": rng.integers(0, 65536, (5, 7), dtype=np.uint16),
        "rgb8": rng.integers(0, 256, (5, 7, 3), dtype=np.uint8),
        "rgb16": rng.integers(0, 65536, (5, 7, 3), dtype=np.uint16),
        "rgba8": rng.integers(0, 256, (5, 7, 4), dtype=np.uint8),
        "rgba16": rng.integers(0, 65536, (5, 7, 4), dtype=np.uint16),
        "la8": rng.integers(0, 256, (5, 7, 2), dtype=np.uint8),
    }
    for name, data in cases.items():
        path = write_png(tmp_path / f"{name}.png", data, bits=16 if data.dtype == np.uint16 else 8)
        back = read_image(path)
        assert back.dtype == data.dtype, name
        np.testing.assert_array_equal(back, data, err_msg=name)


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_float_files_read_back_in_the_shape_written(tmp_path: Path, rng: np.random.Generator,
                                                    channels: int) -> None:
    """A grey EXR and a grey TIFF are both (H, W), as a grey PNG is."""
    shape = (5, 7) if channels == 1 else (5, 7, channels)
    data = rng.random(shape).astype(np.float32)
    for suffix in (".exr", ".tif"):
        back = read_image(write_map(tmp_path / f"x{channels}{suffix}", data))
        assert back.shape == shape, suffix
        np.testing.assert_array_equal(back, data)


def test_float_is_quantised_with_rounding(tmp_path: Path) -> None:
    path = write_png(tmp_path / "f.png", np.array([[0.0, 0.5, 1.0, 1.5]]), bits=16)
    np.testing.assert_array_equal(read_image(path), [[0, 32768, 65535, 65535]])


def test_integer_images_are_taken_as_their_full_range(tmp_path: Path) -> None:
    ramp16 = np.array([[0, 257, 32768, 65535]], dtype=np.uint16)
    ramp8 = np.array([[0, 1, 128, 255]], dtype=np.uint8)
    # 16 → 8 bits: v / 257 rounded; 8 → 16 bits: v · 257 (full range to full range)
    np.testing.assert_array_equal(read_image(write_png(tmp_path / "a.png", ramp16)),
                                  [[0, 1, 128, 255]])
    np.testing.assert_array_equal(read_image(write_png(tmp_path / "b.png", ramp8, bits=16)),
                                  [[0, 257, 32896, 65535]])
    np.testing.assert_array_equal(read_image(write_png(tmp_path / "c.png", ramp16, bits=16)),
                                  ramp16)
    for dtype in (np.int32, np.int64, np.uint32, np.int8):
        with pytest.raises(furao.FuraoError, match="integer images must be uint8 or uint16"):
            write_png(tmp_path / "d.png", np.zeros((2, 2), dtype=dtype))
    assert not (tmp_path / "d.png").exists()
    mask = np.array([[True, False]])  # a mask: 0 / 1
    np.testing.assert_array_equal(read_image(write_png(tmp_path / "m.png", mask)), [[255, 0]])


def test_float_maps_take_integer_images_as_their_full_range(tmp_path: Path) -> None:
    ramp16 = np.array([[0, 32768, 65535]], dtype=np.uint16)
    for suffix in (".exr", ".tif"):
        back = read_image(write_map(tmp_path / f"r{suffix}", ramp16))
        np.testing.assert_allclose(back, [[0.0, 32768 / 65535, 1.0]], rtol=0, atol=1e-7)


def test_a_16_bit_png_is_read_and_closed(tmp_path: Path) -> None:
    import gc
    import warnings

    path = write_png(tmp_path / "p16.png", np.linspace(0, 1, 36).reshape(3, 4, 3), bits=16)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        data = read_image(path)
        gc.collect()  # an unclosed reader warns when it is collected
    assert [w for w in caught if issubclass(w.category, ResourceWarning)] == []
    assert data.dtype == np.uint16 and data.shape[:2] == (3, 4)


def test_a_file_that_cannot_be_written_is_named_not_its_temporary(tmp_path: Path) -> None:
    from furao.io import write_bytes

    (tmp_path / "folder").mkdir()
    with pytest.raises(furao.FuraoError, match=r"cannot write .*folder: it is a folder"):
        write_bytes(tmp_path / "folder", b"x")
    (tmp_path / "file").write_text("")
    with pytest.raises(furao.FuraoError) as exc:
        write_png(tmp_path / "file" / "x.png", np.zeros((2, 2)))
    assert f"cannot write {tmp_path / 'file' / 'x.png'}:" in str(exc.value)
    assert ".part" not in str(exc.value)


def test_jpeg_and_palette(tmp_path: Path, rng: np.random.Generator) -> None:
    rgb = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "a.jpg", quality=95)
    got = read_image(tmp_path / "a.jpg")
    assert got.shape == (16, 16, 3) and got.dtype == np.uint8
    Image.fromarray(rgb).convert("P").save(tmp_path / "p.png")
    assert read_image(tmp_path / "p.png").shape == (16, 16, 3)


def test_missing_and_corrupt_files(tmp_path: Path) -> None:
    with pytest.raises(furao.FuraoError, match="image file not found"):
        read_image(tmp_path / "nope.png")
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    with pytest.raises(furao.FuraoError, match="cannot read image"):
        read_image(tmp_path / "bad.png")
    (tmp_path / "text.jpg").write_text("not an image")
    with pytest.raises(furao.FuraoError, match="cannot read image"):
        read_image(tmp_path / "text.jpg")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(furao.FuraoError, match="empty.png: the file is empty"):
        read_image(tmp_path / "empty.png")
    with pytest.raises(furao.FuraoError, match="is a folder, not an image file"):
        read_image(tmp_path)
    import tifffile

    with pytest.warns(UserWarning):
        tifffile.imwrite(tmp_path / "none.tif", np.zeros((0, 10), np.uint8))
    with pytest.raises(furao.FuraoError, match="none.tif: it has no pixels"):
        read_image(tmp_path / "none.tif")


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(furao.FuraoError):
        write_png(tmp_path / "x.png", np.zeros((3, 3, 5)))
    assert list(tmp_path.iterdir()) == []
    target = write_png(tmp_path / "ok.png", np.zeros((3, 3)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.png"] and target.exists()


@pytest.mark.parametrize("image", [
    np.full((4, 4), complex(np.nan, 0.0)), np.full((4, 4), 0.5 + 0.9j),
    np.full((4, 4), None, dtype=object), np.full((4, 4), "a"),
])
@pytest.mark.parametrize("suffix", [".png", ".exr", ".tif"])
def test_writers_refuse_what_is_not_a_picture(tmp_path: Path, image: np.ndarray,
                                              suffix: str) -> None:
    with pytest.raises(furao.FuraoError, match=f"cannot write a {image.dtype} image"):
        write_map(tmp_path / f"x{suffix}", image)
    assert list(tmp_path.iterdir()) == []


def test_writer_arguments_are_checked(tmp_path: Path) -> None:
    image = np.zeros((4, 4))
    for bits in (8.0, True, "8"):
        with pytest.raises(furao.FuraoError, match="bits = .* must be 8 or 16"):
            write_png(tmp_path / "x.png", image, bits=bits)  # type: ignore[arg-type]
    with pytest.raises(furao.FuraoError, match="output path must be a str or os.PathLike"):
        write_png(None, image)  # type: ignore[arg-type]
    for fmt in ("bogus", "EXR"):
        with pytest.raises(furao.FuraoError, match=f"fmt = '{fmt}' is not a map format"):
            write_map(tmp_path / "x.png", image, fmt=fmt)
    assert list(tmp_path.iterdir()) == []


def test_a_write_failure_crosses_processes_as_raised(tmp_path: Path) -> None:
    import pickle

    (tmp_path / "ao.png").mkdir()
    with pytest.raises(furao.io.WriteFailed) as info:
        write_png(tmp_path / "ao.png", np.zeros((4, 4)))
    back = pickle.loads(pickle.dumps(info.value))
    assert type(back) is furao.io.WriteFailed and str(back) == str(info.value)
    assert back.reason == "it is a folder" and back.target == tmp_path / "ao.png"

"""Faults: the hostile-input corpus, the pixel and memory guards, and whole output sets.

The write-phase tests kill or pause real ``furao render`` processes at named points of the
writer (the FURAO_TEST_PAUSE_WRITE hook: the writer opens a FIFO ``reached``, then blocks
opening ``go``), so every interleaving is reached deterministically, without sleeps.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import colour as cs
import imageio.v3 as iio
import numpy as np
import pytest
import tifffile
from PIL import Image

import furao
from furao import FuraoError, HeightMap, SSAOParams, batch, colour, io, render, resources, samples
from furao.backends import Backend
from furao.cli import main

CORPUS = Path(__file__).resolve().parent / "data" / "corpus"
SRC = Path(furao.__file__).resolve().parents[1]
OUTPUTS = ("height.png", "ao.png", "albedo.png", "composite.png", "panel.png")

#: Corpus files that must be refused, and a fragment of the one-line error.
REFUSED = {
    "truncated.png": "truncated", "truncated.jpg": "cannot read image",
    "empty.png": "cannot read image", "text.png": "cannot read image",
    "bomb_rgb8.png": "above the limit", "bomb_rgb16.png": "above the limit",
    "bomb_grey16.png": "above the limit", "bomb_palette.png": "above the limit",
    "bomb.tif": "above the limit", "float32_nan.tif": "non-finite",
    "float32_inf.tif": "non-finite", "float64_overflow.tif": "above 1e+08",
    "uint32.tif": "sample type uint32",
}
try:
    import OpenEXR  # noqa: F401
except ImportError:  # without the package, an EXR file is a clear error instead
    REFUSED["float_rgb.exr"] = "needs the OpenEXR package"
#: Corpus files that must render: (height, width, channels) as read, linear or not.
ACCEPTED = {
    "fur.png": ((24, 32, 3), False), "fur.jpg": ((24, 32, 3), False),
    "exif6.png": ((32, 24, 3), False), "exif6.jpg": ((32, 24, 3), False),
    "mode_1bit.png": ((24, 32, 3), False), "mode_cmyk.jpg": ((24, 32, 3), False),
    "mode_palette_transparent.png": ((24, 32, 4), False), "mode_la.png": ((24, 32, 2), False),
    "grey16.png": ((24, 32, 1), False), "la16.png": ((24, 32, 2), False),
    "float32_rgb.tif": ((24, 32, 3), True), "float32_grey.tif": ((24, 32, 1), True),
    "float32_hdr.tif": ((24, 32, 3), True),
    "alpha_hole_white.png": ((24, 32, 4), False), "alpha_hole_black.png": ((24, 32, 4), False),
}
if "float_rgb.exr" not in REFUSED:
    ACCEPTED["float_rgb.exr"] = ((24, 32, 3), True)
EXR = [] if "float_rgb.exr" in REFUSED else ["float_rgb.exr"]


def one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg, f"error message is not one line: {msg!r}"
    return msg


# -- the corpus ------------------------------------------------------------------------------


def test_corpus_is_complete_and_small() -> None:
    names = {p.name for p in CORPUS.iterdir()}
    assert names == set(REFUSED) | set(ACCEPTED)
    assert sum(p.stat().st_size for p in CORPUS.iterdir()) < 256 * 1024


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_corpus_refusals_are_one_line(name: str) -> None:
    with pytest.raises(FuraoError) as exc:
        HeightMap.from_image(CORPUS / name)
    assert REFUSED[name] in one_line(exc)


def test_corpus_renders_on_every_backend(backend: Backend) -> None:
    for name, (shape, linear) in ACCEPTED.items():
        hm = HeightMap.from_image(CORPUS / name)
        assert hm.image.shape == shape and hm.linear == linear, name
        out = render(hm, SSAOParams(samples=8), outputs=("height", "ao", "composite"),
                     backend=backend).outputs
        for key, value in out.items():
            assert np.all(np.isfinite(value)), (name, key)
        assert 0.0 <= out["ao"].min() and out["ao"].max() <= 1.0, name
        assert 0.0 <= out["composite"].min() and out["composite"].max() <= 1.0, name


def test_float_tiff_and_exr_are_linear_light(backend: Backend) -> None:
    linear = tifffile.imread(CORPUS / "float32_rgb.tif").astype(np.float64)
    xyz = np.einsum("ij,...j->...i", colour.RGB_TO_XYZ, linear)
    expected = cs.XYZ_to_Lab(xyz, illuminant=np.array(colour.WHITE_XY))[..., 0]
    for name in ["float32_rgb.tif", *EXR]:
        got = render(HeightMap.from_image(CORPUS / name), outputs="lstar",
                     backend=backend).outputs["lstar"]
        np.testing.assert_allclose(got, expected, atol=2e-3, err_msg=name)
        assert got.max() > 90.0  # not the all-black of a misread float file


def test_exif_orientation_is_applied() -> None:
    stored = np.asarray(Image.open(CORPUS / "fur.png"))
    upright = np.rot90(stored, -1)  # orientation 6: turn 90° clockwise to display
    np.testing.assert_array_equal(io.read_image(CORPUS / "exif6.png"), upright)
    jpeg = io.read_image(CORPUS / "exif6.jpg").astype(int)
    assert jpeg.shape == upright.shape and np.abs(jpeg - upright).mean() < 8
    assert tuple(jpeg[1, -2]) > (200, -1, -1) and jpeg[1, -2, 1] < 60  # red corner, top right


def _direct_masked_blur(values: np.ndarray, cover: np.ndarray, sigma: float) -> np.ndarray:
    """Σ w·c·x / Σ w·c by direct 2-D convolution (clamp edges), the independent reference."""
    r = int(np.ceil(3 * sigma))
    h, w = values.shape
    num = np.zeros((h, w))
    den = np.zeros((h, w))
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            wt = np.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
            ys = np.clip(np.arange(h) + dy, 0, h - 1)
            xs = np.clip(np.arange(w) + dx, 0, w - 1)
            num += wt * (values * cover)[np.ix_(ys, xs)]
            den += wt * cover[np.ix_(ys, xs)]
    return num / den


def test_alpha_holes_do_not_touch_their_neighbours(backend: Backend) -> None:
    outs = ("lstar", "lstar_blurred", "height", "normals", "ao", "composite")
    got = {}
    for hidden in ("white", "black"):
        hm = HeightMap.from_image(CORPUS / f"alpha_hole_{hidden}.png", normalize=True)
        got[hidden] = render(hm, SSAOParams(samples=16, blur=4), outputs=outs,
                             backend=backend).outputs
    fur = np.asarray(Image.open(CORPUS / "alpha_hole_white.png"))[..., 3] > 0
    for key in outs:
        diff = np.abs(got["white"][key] - got["black"][key])
        assert diff[fur].max() <= 1e-5, (key, float(diff[fur].max()))
    # the de-shading blur averages fur pixels only: a direct masked convolution
    lstar = got["white"]["lstar"].astype(np.float64)
    ref = _direct_masked_blur(lstar, fur.astype(np.float64), 2.0)
    np.testing.assert_allclose(got["white"]["lstar_blurred"][fur], ref[fur], atol=2e-3)
    # holes are open: A = 1, and the composite is the background (black)
    assert np.all(got["white"]["ao"][~fur] == 1.0)
    assert np.all(got["white"]["composite"][~fur] == 0.0)
    # the fill is a weighted mean of fur: normalize's min-max is the fur's own
    height = got["white"]["height"]
    assert height[fur].min() == pytest.approx(0.0, abs=1e-6)
    assert height[fur].max() == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("method", ["horizon", "hemisphere", "sao"])
def test_holes_never_occlude_whatever_the_height_range(backend: Backend, method: str) -> None:
    # linear HDR light with invert: h = 1 − L*/100 ≈ −23, far outside [0, 1], and the fur
    # lies far behind a hole depth made for heights in [0, 1]; a flat plane must stay open
    image = np.full((24, 24, 4), 1e4, np.float32)
    image[..., 3] = 1.0
    image[9:15, 9:15, 3] = 0.0
    fur = image[..., 3] > 0
    for invert in (True, False):
        hm = HeightMap.from_array(image, linear=True, invert=invert)
        params = SSAOParams(method=method, samples=16, slices=4, steps=4, radius=4.0,
                            height_scale=4.0, blur=0)
        out = render(hm, params, outputs=("height", "ao"), backend=backend).outputs
        assert (out["height"][fur].min() < -20.0) == invert
        np.testing.assert_array_equal(out["ao"], 1.0, err_msg=f"invert={invert}")


# -- pixel limit and memory guard ------------------------------------------------------------


def test_pixel_limit_guards_every_decode_path(tmp_path: Path) -> None:
    for name in ["grey16.png", "la16.png", "fur.png", "fur.jpg", "float32_rgb.tif", *EXR,
                 "mode_palette_transparent.png"]:
        with pytest.raises(FuraoError) as exc:
            io.read_image(CORPUS / name, max_pixels=100)
        assert "above the limit of 100" in one_line(exc), name
        assert io.read_image(CORPUS / name, max_pixels=24 * 32).shape[:2] in ((24, 32),)
    with pytest.raises(FuraoError, match="above the limit"):
        HeightMap.from_sample(64, max_pixels=1000)
    with pytest.raises(FuraoError, match="above the limit"):
        render(HeightMap.from_sample(32), outputs="height", backend="numpy", max_pixels=1000)


def test_memory_guard_refuses_before_computing(backend: Backend,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    hm = HeightMap.from_sample(64, 2)
    monkeypatch.setenv(resources.MEMORY_LIMIT_ENV, str(16 * 2**20))
    with pytest.raises(FuraoError) as exc:
        render(hm, SSAOParams(samples=4), backend=backend)
    msg = one_line(exc)
    assert "needs about 3" in msg and "16.0 MiB is available" in msg
    assert "lower the image size" in msg
    assert hm.cache_for(backend.name, backend.precision) == {}  # nothing was computed
    monkeypatch.setenv(resources.MEMORY_LIMIT_ENV, str(2**40))
    assert render(hm, SSAOParams(samples=4), backend=backend).outputs["ao"].shape == (64, 64)


def test_memory_estimate_bounds_the_measured_numpy_peak() -> None:
    import tracemalloc

    be = furao.backends.get("numpy")
    hm = HeightMap.from_sample(128, 4)
    plan_needs = {"lstar", "ab", "height", "lstar_blurred", "albedo", "depth", "normals",
                  "ao", "composite"}
    need = resources.estimate(plan_needs, 128, 128, 3, 1, 4, be.impl)
    tracemalloc.start()
    render(hm, SSAOParams(samples=8), outputs=("height", "albedo", "ao", "composite"),
           backend=be)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak <= need.host_total - resources.BASE_BYTES + 12 * 2**20


def test_out_of_memory_inside_a_backend_is_a_clear_error(
        backend: Backend, monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*args: object, **kwargs: object) -> None:
        raise MemoryError("Unable to allocate 12.0 GiB for an array")

    monkeypatch.setattr(backend.impl, "ssao", fail)
    with pytest.raises(FuraoError) as exc:
        render(HeightMap.from_sample(16, 1), SSAOParams(samples=4), backend=backend)
    assert f"out of memory on {backend.name} in the ssao stage" in one_line(exc)
    assert resources.is_out_of_memory(RuntimeError("clEnqueue: MEM_OBJECT_ALLOCATION_FAILURE"))
    assert not resources.is_out_of_memory(RuntimeError("kernel build failed"))


# -- output folder checks --------------------------------------------------------------------


def test_output_folder_problems_are_found_before_computing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    def no_render(*args: object, **kwargs: object) -> None:
        raise AssertionError("rendered before checking the output folder")

    import furao.scene.view  # noqa: F401 - first imported under the patch, it would keep it

    for holder in ("furao.pipeline", "furao.scene.view"):
        monkeypatch.setattr(f"{holder}.render", no_render)
    (tmp_path / "file").write_text("x")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    cases = [("", "output folder is an empty name"),
             (str(tmp_path / "file"), "exists and is not a folder"),
             (str(tmp_path / "file" / "sub"), "is not a folder")]
    if os.geteuid() != 0:  # root writes anywhere
        cases.append((str(locked / "out"), "is not writable"))
    for outdir, message in cases:
        assert main(["render", "--size", "16", "--backend", "numpy", "-o", outdir]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert main(["render", str(CORPUS / "fur.png"), "--size", "64", "-o",
                 str(tmp_path / "o")]) == 2
    assert "--size" in capsys.readouterr().err


# -- whole output sets: in process -----------------------------------------------------------


def _writers(tag: str, names: tuple[str, ...] = ("a.txt", "b.txt", "sub/c.txt")
             ) -> dict[str, object]:
    return {n: (lambda p, n=n: p.write_text(f"{tag}:{n}")) for n in names}


def _text(text: str) -> object:
    return lambda p: p.write_text(text)


def _contents(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


def test_output_set_failure_names_the_file_and_keeps_the_previous_set(tmp_path: Path) -> None:
    io.write_output_set(tmp_path, _writers("old"))
    before = _contents(tmp_path)
    files = _writers("new")

    def full_disk(path: Path) -> None:
        path.write_text("partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    files["b.txt"] = full_disk
    with pytest.raises(FuraoError) as exc:
        io.write_output_set(tmp_path, files)  # type: ignore[arg-type]
    msg = one_line(exc)
    assert "b.txt" in msg and "no space left" in msg and "left as it was" in msg
    assert _contents(tmp_path) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(io.SET_PREFIX)] == []


def test_a_writers_own_error_names_the_file_and_keeps_the_previous_set(tmp_path: Path) -> None:
    io.write_output_set(tmp_path, _writers("old"))
    before = _contents(tmp_path)
    files = _writers("new")

    def broken(path: Path) -> None:
        raise RuntimeError("boom")

    for writer, text in ((broken, "boom"),
                         (io.png_writer(np.full((4, 4), np.nan)), "NaN or Inf values")):
        files["b.txt"] = writer
        with pytest.raises(FuraoError) as exc:
            io.write_output_set(tmp_path, files)  # type: ignore[arg-type]
        msg = one_line(exc)
        assert "cannot write b.txt" in msg and text in msg and "left as it was" in msg
        assert _contents(tmp_path) == before


def test_a_sub_folder_blocked_by_a_file_is_refused_before_any_rename(tmp_path: Path) -> None:
    io.write_output_set(tmp_path, _writers("old"))
    (tmp_path / "maps").write_text("a file where the set wants a folder")
    before = _contents(tmp_path)
    with pytest.raises(FuraoError) as exc:
        io.write_output_set(tmp_path, {**_writers("new"), "maps/d.txt": _text("new")})
    msg = one_line(exc)
    assert "cannot write maps/d.txt" in msg and "maps is there and is not a folder" in msg
    assert _contents(tmp_path) == before  # the old set, every file
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(io.SET_PREFIX)] == []


def _refuse_renames_onto(monkeypatch: pytest.MonkeyPatch, *targets: Path) -> None:
    """os.replace onto ``targets`` fails as it does onto a file that another user owns in a
    sticky shared folder, or an immutable one (EPERM); other renames run."""
    real = os.replace

    def replace(src: object, dst: object) -> None:
        if Path(str(dst)) in targets:
            raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))
        real(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(io.os, "replace", replace)


@pytest.mark.parametrize("links", [True, False])
def test_a_rename_failing_part_way_puts_the_old_set_back(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, links: bool) -> None:
    """The files moved before the failing one get their old versions back (kept as hard
    links, or copies where the file system has none); a file the old set lacked is removed,
    and so is a sub-folder made for the new set."""
    out = tmp_path / "out"
    io.write_output_set(out, _writers("old"))
    before = _contents(out)
    if not links:
        def no_link(*args: object, **kwargs: object) -> None:
            raise OSError(errno.EPERM, "Operation not permitted")
        monkeypatch.setattr(io.os, "link", no_link)
    _refuse_renames_onto(monkeypatch, out / "sub" / "c.txt")
    files = {"new.txt": _text("new"), **_writers("new"), "fresh/d.txt": _text("new")}
    with pytest.raises(FuraoError) as exc:
        io.write_output_set(out, files)  # type: ignore[arg-type]
    msg = one_line(exc)
    assert "cannot write sub/c.txt" in msg and "cannot be replaced" in msg
    assert "left as it was" in msg and io.SET_PREFIX not in msg
    assert _contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt", "sub"]
    monkeypatch.undo()
    io.write_output_set(out, _writers("after"))  # nothing left to roll forward, no lock held
    assert _contents(out) == {k: v.replace("old", "after") for k, v in before.items()}


def test_a_rename_failing_for_want_of_room_is_storage_full(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A rename refused for want of room is the StorageFull a batch stops on, and does not
    claim the file there cannot be replaced (there is none)."""
    real = os.replace

    def replace(src: object, dst: object) -> None:
        if Path(str(dst)).name == "b.txt" and "replaced" not in str(src):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        real(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises(io.StorageFull) as exc:
        io.write_output_set(tmp_path / "out", _writers("new"))
    msg = one_line(exc)
    assert "cannot write b.txt" in msg and "no space left on the device" in msg
    assert "cannot be replaced" not in msg and "left as it was" in msg
    assert not (tmp_path / "out").exists()  # the folder it made is gone again


def test_a_set_that_fails_leaves_no_folder_it_made(tmp_path: Path) -> None:
    def broken(path: Path) -> None:
        raise RuntimeError("boom")

    target = tmp_path / "new" / "deeper"
    with pytest.raises(FuraoError, match="boom"):
        io.write_output_set(target, {"a.txt": _text("x"), "b.txt": broken})
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()  # a folder that was there stays, empty or not
    with pytest.raises(FuraoError, match="boom"):
        io.write_output_set(tmp_path / "kept", {"a.txt": broken})
    assert [p.name for p in tmp_path.iterdir()] == ["kept"]
    assert list((tmp_path / "kept").iterdir()) == []


def test_a_set_replaces_the_files_its_patterns_name(tmp_path: Path) -> None:
    io.write_output_set(tmp_path, {f"frames/f_{k}.txt": _text("long") for k in range(4)})
    (tmp_path / "frames" / "notes.txt").write_text("kept")
    (tmp_path / "other.txt").write_text("kept")
    io.write_output_set(tmp_path, {f"frames/f_{k}.txt": _text("short") for k in range(2)},
                        replaces=("frames/f_*.txt",))
    assert _contents(tmp_path) == {"frames/f_0.txt": "short", "frames/f_1.txt": "short",
                                   "frames/notes.txt": "kept", "other.txt": "kept"}


@pytest.mark.parametrize(("image", "text"), [
    (np.full((3, 4), np.nan), "NaN or Inf values (first at (0, 0): nan)"),
    (np.array([[0.5, np.inf]]), "first at (0, 1): inf"),
    (np.zeros((0, 4)), "empty image"),
])
@pytest.mark.parametrize("suffix", [".png", ".exr", ".tif"])
def test_writers_refuse_nan_inf_and_empty_images(tmp_path: Path, image: np.ndarray, text: str,
                                                 suffix: str) -> None:
    with pytest.raises(FuraoError) as exc:
        io.write_map(tmp_path / f"x{suffix}", image)
    assert text in one_line(exc)
    assert list(tmp_path.iterdir()) == []


def test_output_set_permissions_follow_the_umask(tmp_path: Path) -> None:
    for umask, mode in ((0o022, 0o644), (0o027, 0o640), (0o002, 0o664)):
        old = os.umask(umask)
        try:
            paths = io.write_output_set(tmp_path / f"u{umask:o}", {
                "x.png": lambda p: io.write_png(p, np.zeros((2, 2))),
                "d/y.txt": lambda p: p.write_text("y")})
        finally:
            os.umask(old)
        for p in paths:
            assert p.stat().st_mode & 0o777 == mode, (p, oct(p.stat().st_mode))
    current = os.umask(0o022)
    os.umask(current)
    single = io.write_png(tmp_path / "z.png", np.zeros((2, 2)))  # a single atomic file too
    assert single.stat().st_mode & 0o777 == 0o666 & ~current


def test_stale_temporaries_are_cleaned_but_live_ones_kept(tmp_path: Path) -> None:
    io.write_output_set(tmp_path, _writers("one"))
    dead = tmp_path / f"{io.SET_PREFIX}dead"
    dead.mkdir()
    (dead / io.OWNER_NAME).write_text("")
    (dead / "a.txt").write_text("junk")
    (tmp_path / ".a.txt.x1y2.part").write_text("junk")
    live = tmp_path / f"{io.SET_PREFIX}live"
    live.mkdir()
    fd = os.open(live / io.OWNER_NAME, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        io.write_output_set(tmp_path, _writers("two"))
        assert not dead.exists() and not (tmp_path / ".a.txt.x1y2.part").exists()
        assert live.exists()
    finally:
        os.close(fd)
    assert _contents(tmp_path) == {k: f"two:{k}" for k in ("a.txt", "b.txt", "sub/c.txt")}
    # nothing of the mechanism stays in the folder but the set (and the live writer's)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{io.SET_PREFIX}live", "a.txt",
                                                          "b.txt", "sub"]


def test_output_set_keys_are_checked(tmp_path: Path) -> None:
    for files in ({}, {"../x": lambda p: None}, {"/abs": lambda p: None},
                  {"a/b/c.png": lambda p: None}, {"x.png": "not callable"},
                  {".furao-set-x/a.png": lambda p: None}):
        with pytest.raises(FuraoError):
            io.write_output_set(tmp_path, files)  # type: ignore[arg-type]
    with pytest.raises(FuraoError, match="wrote no file"):
        io.write_output_set(tmp_path, {"x.png": lambda p: None})
    # only the set folders' own prefix is reserved: a file named like the project is fine
    io.write_output_set(tmp_path, {".furao_cat.bake.json": _text("{}"),
                                   "furao_cat/.furao_cat.json": _text("{}")})
    assert (tmp_path / "furao_cat" / ".furao_cat.json").read_text() == "{}"


# -- whole output sets: real processes killed or paused in the write phase -------------------


def _env(pause: str | None = None) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(SRC), FURAO_BACKEND="numpy")
    if pause:
        env[io.PAUSE_ENV] = pause
    return env


def _cli(seed: int, outdir: Path) -> list[str]:
    return [sys.executable, "-m", "furao.cli", "render", "--size", "24", "--steps", "2",
            "--seed", str(seed), "-o", str(outdir)]


@contextmanager
def paused(seed: int, outdir: Path, point: str, hook: Path,
           command: list[str] | None = None) -> Iterator[subprocess.Popen[str]]:
    """A render (``command``, else the built-in fur's of ``seed``) paused at ``point`` of its
    writer (the hook's FIFOs live in ``hook``)."""
    hook.mkdir()
    os.mkfifo(hook / "reached")
    os.mkfifo(hook / "go")
    reached = os.open(hook / "reached", os.O_RDONLY | os.O_NONBLOCK)
    proc = subprocess.Popen(command or _cli(seed, outdir), env=_env(f"{point}:{hook}"),
                            text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        data = b""
        while not data:
            ready, _, _ = select.select([reached], [], [], 1.0)
            if ready:
                data = os.read(reached, 100)
            elif proc.poll() is not None:
                raise AssertionError(f"render ended before {point}: {proc.communicate()}")
        assert data.decode() == point
        yield proc
    finally:
        os.close(reached)
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def release(hook: Path, proc: subprocess.Popen[str]) -> None:
    """Let a paused render go on (fails, instead of hanging, if it has ended)."""
    while True:
        try:
            os.close(os.open(hook / "go", os.O_WRONLY | os.O_NONBLOCK))
            return
        except OSError as exc:  # ENXIO: the render is not (yet) waiting on the FIFO
            if exc.errno != errno.ENXIO:
                raise
        if proc.poll() is not None:
            raise AssertionError(f"render ended while paused: {proc.communicate()}")
        select.select([], [], [], 0.05)


def test_a_kill_while_a_failed_commit_is_undone_is_finished_by_the_next_write(
        tmp_path: Path) -> None:
    """The undo of a failed commit is journalled first: a writer killed half-way through
    putting the old files back leaves a journal that :func:`furao.io.recover` (or the next
    write) finishes, so the folder holds the old set, not a mix."""
    out = tmp_path / "out"
    io.write_output_set(out, _writers("old"))
    before = _contents(out)
    refused = out / "sub" / "c.txt"
    child = f"""
import errno, os
from pathlib import Path
from furao import io
real = os.replace
def replace(src, dst):
    if Path(str(dst)) == Path({str(refused)!r}) and "replaced" not in str(src):
        raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))
    real(src, dst)
io.os.replace = replace
io.write_output_set({str(out)!r}, {{n: (lambda p, n=n: Path(p).write_text("new:" + n))
                                  for n in ("a.txt", "b.txt", "sub/c.txt")}})
"""
    with paused(0, out, "undo", tmp_path / "hook", [sys.executable, "-c", child]) as proc:
        assert _contents(out)["a.txt"] == "new:a.txt"  # moved, not yet put back
        proc.kill()
        proc.wait()
    io.recover(out)
    assert _contents(out) == before
    assert [p for p in out.iterdir() if p.name.startswith(io.SET_PREFIX)] == []


def test_a_folder_removed_while_a_writer_waits_for_its_lock_is_made_again(
        tmp_path: Path) -> None:
    """A failed set removes the output folder it made, under the folder's lock; a writer
    that opened that folder meanwhile and waits on its lock makes it anew instead of
    writing into a removed folder."""
    import threading
    import time

    root = tmp_path / "out"
    root.mkdir()
    seen: list[bool] = []

    def writer() -> None:
        with io._folder_lock(root, make=True):
            seen.append(root.is_dir())
            (root / "mine").write_text("x")

    with io._folder_lock(root):
        thread = threading.Thread(target=writer)
        thread.start()
        time.sleep(0.2)  # most often the writer waits on the old folder's lock by now
        root.rmdir()
    thread.join(10)
    assert seen == [True] and (root / "mine").read_text() == "x"


@pytest.fixture(scope="module")
def reference_sets(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict[str, bytes]]:
    """The complete sets of seeds 1 and 2, rendered in process."""
    sets = {}
    for seed in (1, 2):
        out = tmp_path_factory.mktemp(f"ref{seed}")
        assert main(["render", "--size", "24", "--steps", "2", "--seed", str(seed),
                     "--backend", "numpy", "-o", str(out)]) == 0
        sets[seed] = {n: (out / n).read_bytes() for n in OUTPUTS}
    assert sets[1] != sets[2]
    return sets


def which_set(folder: Path, sets: dict[int, dict[str, bytes]]) -> int:
    """The seed whose complete set ``folder`` holds; fails on a mixed or partial set."""
    found = {n: (folder / n).read_bytes() for n in OUTPUTS if (folder / n).exists()}
    for seed, files in sets.items():
        if found == files:
            return seed
    raise AssertionError(f"mixed or partial set: {sorted(found)}")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()
                  if p.name.startswith(io.SET_PREFIX) or p.name.endswith(".part"))


@pytest.mark.parametrize("point", ["before-write", "written:ao.png", "before-commit",
                                   "renamed:ao.png"])
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_killed_render_never_leaves_a_mixed_set(tmp_path: Path, point: str, signum: int,
                                                reference_sets: dict[int, dict[str, bytes]]
                                                ) -> None:
    out = tmp_path / "out"
    assert main(["render", "--size", "24", "--steps", "2", "--seed", "1", "--backend",
                 "numpy", "-o", str(out)]) == 0
    committing = point.startswith("renamed:")
    with paused(2, out, point, tmp_path / "hook") as proc:
        proc.send_signal(signum)
        if signum == signal.SIGTERM and committing:
            release(tmp_path / "hook", proc)  # SIGTERM waits for the last rename
        rc = proc.wait(timeout=120)
    assert rc == (-9 if signum == signal.SIGKILL else 143)
    if signum == signal.SIGTERM:
        # the handler ran every cleanup: no temporaries, one whole set
        assert _leftovers(out) == []
        assert which_set(out, reference_sets) == (2 if committing else 1)
        return
    if not committing:
        assert which_set(out, reference_sets) == 1
    # the next write into the folder first finishes or removes what the killed run left
    io.recover(out)
    assert _leftovers(out) == []
    assert which_set(out, reference_sets) == (2 if committing else 1)


def test_a_rerun_after_a_killed_batch_commit_never_skips_a_mixed_set(tmp_path: Path) -> None:
    """Killed while moving one image's set into place, a batch leaves a journal; the next
    batch finishes it before deciding what is done, so the image is not skipped as made
    with the old settings while it holds a file of the killed run."""
    photos = tmp_path / "photos"
    photos.mkdir()
    for k in range(2):
        iio.imwrite(photos / f"img{k}.png", samples.fur((24, 16), seed=k).image)
    out = tmp_path / "out"
    base = ["render", str(photos), "-o", str(out), "--outputs", "height,normal",
            "--backend", "numpy", "--no-progress"]
    assert main(base) == 0
    first = {n: (out / "img0" / n).read_bytes() for n in ("height.png", "normal.png")}
    command = [sys.executable, "-m", "furao.cli", *base, "--normal-y", "directx"]
    with paused(0, out, "renamed:img0/normal.png", tmp_path / "hook", command) as proc:
        proc.kill()
        proc.wait(timeout=120)
    report = batch.run_batch(batch.find_images([photos]), batch.BakeSettings(
        maps=("height", "normal"), backend="numpy"), out, progress=False)
    assert [Path(str(o.source)).name for o in report.done] == ["img0.png"]
    assert report.skipped and _leftovers(out) == []
    assert {n: (out / "img0" / n).read_bytes() for n in first} == first


def test_concurrent_renders_end_with_one_complete_set(
        tmp_path: Path, reference_sets: dict[int, dict[str, bytes]]) -> None:
    out = tmp_path / "out"
    with paused(1, out, "before-commit", tmp_path / "h1") as first, \
            paused(2, out, "before-commit", tmp_path / "h2") as second:
        # both have computed and written their whole sets; now both commit at once
        release(tmp_path / "h1", first)
        release(tmp_path / "h2", second)
        assert first.wait(timeout=120) == 0 and second.wait(timeout=120) == 0
    assert which_set(out, reference_sets) in (1, 2)
    assert _leftovers(out) == []

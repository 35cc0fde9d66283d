"""Batch baking: inputs, naming, failures, skipping complete outputs, local processes."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

import furao
from furao.batch import BakeSettings, find_images, is_batch, outputs_complete, run_batch
from furao.cli import main
from furao.io import read_image, write_map, write_png
from furao.maps import parse_pack
from furao.params import SSAOParams
from furao.validation import FuraoError

FAST = ["--backend", "numpy", "--steps", "2", "--no-progress"]


def _images(folder: Path, count: int, size: int = 20) -> list[Path]:
    rng = np.random.default_rng(7)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        paths.append(folder / f"img{i:02d}.png")
        write_png(paths[-1], rng.integers(0, 256, (size, size + i, 3), dtype=np.uint8))
    return paths


def test_find_images_takes_files_folders_and_globs(tmp_path: Path) -> None:
    a = _images(tmp_path / "a", 3)
    b = _images(tmp_path / "b", 2)
    (tmp_path / "a" / "notes.txt").write_text("not an image")
    found = find_images([str(b[1]), str(tmp_path / "a"), str(tmp_path / "b" / "*.png")])
    assert found == [b[1], *a, b[0]]  # in order, each once
    with pytest.raises(FuraoError, match="image file not found"):
        find_images([str(tmp_path / "missing.png")])
    with pytest.raises(FuraoError, match="no image file matches"):
        find_images([str(tmp_path / "*.jpg")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FuraoError, match="no image file"):
        find_images([str(tmp_path / "empty")])
    write_map(tmp_path / "b" / "linear.exr", np.full((4, 4, 3), 0.5, dtype=np.float32))
    assert find_images([str(tmp_path / "b")]) == [*b, tmp_path / "b" / "linear.exr"]


def test_batch_renders_every_image_and_lists_the_failure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    images = _images(tmp_path / "in", 3)
    (tmp_path / "in" / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "out"
    assert main(["render", str(tmp_path / "in"), "-o", str(out), *FAST]) == 1
    text = capsys.readouterr().out
    assert "rendered 3" in text and "failed 1" in text
    assert "failed: cannot read image " in text and text.count("broken.png") == 1
    for image in images:
        assert sorted(p.name for p in (out / image.stem).iterdir() if p.name[0] != ".") == sorted(
            f"{m}.png" for m in ("height", "ao", "albedo", "composite", "normal", "cavity",
                                 "panel"))
        assert read_image(out / image.stem / "ao.png").shape == read_image(image).shape[:2]
    assert not (out / "broken").exists()


def test_a_file_is_itself_whatever_its_name(tmp_path: Path) -> None:
    (image,) = _images(tmp_path / "in", 1)
    for name in ("fur [2].png", "star*.png", "q?.png"):
        named = image.with_name(name)
        named.write_bytes(image.read_bytes())
        assert find_images(str(named)) == [named]  # one string is one pattern
        assert not is_batch([str(named)])
        out = tmp_path / f"out-{name}"
        assert main(["render", str(named), "-o", str(out), *FAST, "--outputs", "ao"]) == 0
        assert (out / "ao.png").is_file()  # one image: its maps in the folder itself


def test_a_folder_is_itself_whatever_its_name(tmp_path: Path) -> None:
    images = _images(tmp_path / "photos [2]", 2)
    assert find_images(str(tmp_path / "photos [2]")) == images
    assert is_batch([str(tmp_path / "photos [2]")])


def test_globs_take_image_files_only(tmp_path: Path) -> None:
    images = _images(tmp_path / "in", 2)
    (tmp_path / "in" / "notes.txt").write_text("not an image")
    assert find_images([str(tmp_path / "in" / "*")]) == images
    (tmp_path / "txt").mkdir()
    (tmp_path / "txt" / "notes.txt").write_text("not an image")
    with pytest.raises(FuraoError, match="no image file matches"):
        find_images([str(tmp_path / "txt" / "*")])


def test_run_batch_lists_an_unreadable_input_and_checks_its_folder(tmp_path: Path) -> None:
    (image,) = _images(tmp_path / "in", 1)
    settings = BakeSettings(backend="numpy", maps="ao", ssao=SSAOParams(samples=4))
    assert settings.maps == ("ao",)
    report = run_batch([str(image), str(tmp_path / "missing.png")], settings,
                       tmp_path / "out", progress=False)
    assert [o.source for o in report.done] == [str(image)]
    assert len(report.failed) == 1 and "image file not found" in report.failed[0].error
    (tmp_path / "file").write_text("")
    with pytest.raises(FuraoError, match="exists and is not a folder"):
        run_batch([str(image)], settings, tmp_path / "file", progress=False)


@pytest.mark.parametrize(("options", "message"), [
    ({"blur_sigma": -1.0}, "HeightMap.blur_sigma = -1.0 is out of range"),
    ({"illumination_sigma": 0.0}, "illumination_sigma"),
    ({"deshade": "median"}, "deshade"),
    ({"backend": "bogus"}, "unknown backend 'bogus'"),
    ({"precision": "float16"}, "BakeSettings.precision"),
])
def test_bake_settings_check_the_texture_options_and_backend(options, message) -> None:
    with pytest.raises((FuraoError, ValueError), match=message):
        BakeSettings(**options)


def test_an_image_named_like_the_project_bakes(tmp_path: Path) -> None:
    (image,) = _images(tmp_path / "in", 1)
    image = image.rename(image.with_name("furao_cat.png"))
    out = tmp_path / "out"
    assert main(["render", str(tmp_path / "in"), "-o", str(out), *FAST, "--outputs", "ao"]) == 0
    assert read_image(out / "furao_cat" / "ao.png").shape == read_image(image).shape[:2]


def test_name_template_and_outputs_selection(tmp_path: Path) -> None:
    _images(tmp_path / "in", 2)
    out = tmp_path / "out"
    assert main(["render", str(tmp_path / "in" / "*.png"), "-o", str(out), *FAST,
                 "--name", "{stem}_{map}.{ext}", "--outputs", "ao,normal",
                 "--pack", "{stem}-orm.png=R:ao,G:normal.g"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.name[0] != ".") == [
        "img00-orm.png", "img00_ao.png", "img00_normal.png",
        "img01-orm.png", "img01_ao.png", "img01_normal.png"]


@pytest.mark.parametrize(("options", "message"), [
    (["--pack", "orm.png=R:ao", "--pack", "orm.png=G:ao"], "--pack orm.png is given twice"),
    (["--pack", "ao.png=R:height"], "map ao and --pack ao.png would both write ao.png"),
    (["--name", "x.{ext}"], "map height and map ao would both write x.png: give --name a "
                            "template with {map}"),
])
def test_two_outputs_of_one_image_with_one_name_are_an_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], options: list[str],
        message: str) -> None:
    (image,) = _images(tmp_path / "in", 1)
    assert main(["render", str(image), "-o", str(tmp_path / "o"), *FAST, "--outputs",
                 "height,ao", *options]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_same_stems_in_two_folders_are_an_error_not_an_overwrite(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _images(tmp_path / "a", 1)
    _images(tmp_path / "b", 1)
    assert main(["render", str(tmp_path / "a"), str(tmp_path / "b"), "-o",
                 str(tmp_path / "o"), *FAST]) == 2
    assert "would both write img00/height.png" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_rerun_skips_complete_outputs_until_input_is_newer_or_forced(tmp_path: Path) -> None:
    images = _images(tmp_path / "in", 2)
    settings = BakeSettings(ssao=SSAOParams(samples=4), backend="numpy", maps=("ao", "height"))
    out = tmp_path / "out"
    first = run_batch([str(p) for p in images], settings, out, progress=False)
    assert len(first.done) == 2 and not first.skipped
    ao = out / "img00" / "ao.png"
    assert outputs_complete(str(images[0]), [ao, out / "img00" / "height.png"])
    stamp = ao.stat().st_mtime_ns
    again = run_batch([str(p) for p in images], settings, out, progress=False)
    assert not again.done and again.skipped == [str(p) for p in images]
    assert ao.stat().st_mtime_ns == stamp
    (out / "img01" / "height.png").unlink()  # incomplete set
    future = stamp + 10**9
    os.utime(images[0], ns=(future, future))  # input newer than its outputs
    third = run_batch([str(p) for p in images], settings, out, progress=False)
    assert sorted(o.source for o in third.done) == sorted(str(p) for p in images)
    forced = run_batch([str(p) for p in images], settings, out, progress=False, force=True)
    assert len(forced.done) == 2


def test_a_rerun_with_other_settings_renders_again(tmp_path: Path) -> None:
    images = [str(p) for p in _images(tmp_path / "in", 2)]
    settings = BakeSettings(ssao=SSAOParams(samples=4), backend="numpy", maps=("ao",))
    out = tmp_path / "out"
    assert len(run_batch(images, settings, out, progress=False).done) == 2
    assert (out / "img00" / ".img00.bake.json").is_file()
    assert run_batch(images, settings, out, progress=False).skipped == images
    before = (out / "img00" / "ao.png").read_bytes()
    other = dataclasses.replace(settings, ssao=SSAOParams(samples=4, method="sao"))
    redone = run_batch(images, other, out, progress=False)
    assert len(redone.done) == 2 and not redone.skipped
    assert (out / "img00" / "ao.png").read_bytes() != before
    assert run_batch(images, other, out, progress=False).skipped == images
    (out / "img01" / ".img01.bake.json").write_text("not a record")
    assert run_batch(images, other, out, progress=False).skipped == images[:1]


def test_the_settings_digest_sees_every_setting_and_a_flow_maps_pixels() -> None:
    from furao.batch import settings_digest
    from furao.direction import DirectionOptions
    from furao.maps import MAP_NAMES

    base = BakeSettings(maps=MAP_NAMES)  # every map, the direction map included
    assert settings_digest(base) == settings_digest(BakeSettings(maps=MAP_NAMES))
    flow = np.zeros((8, 8, 3), np.uint8)
    edited = flow.copy()
    edited[3, 4, 0] = 9
    digests = {settings_digest(s) for s in (
        base, dataclasses.replace(base, cavity_scale=3.0),
        dataclasses.replace(base, ssao=SSAOParams(radius="3%")),
        dataclasses.replace(base, direction=DirectionOptions(flow_map=flow)),
        dataclasses.replace(base, direction=DirectionOptions(flow_map=edited)))}
    assert len(digests) == 5


def test_one_image_is_always_rendered(tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    (image,) = _images(tmp_path / "in", 1)
    for _ in range(2):
        assert main(["render", str(image), "-o", str(tmp_path / "o"), *FAST]) == 0
        assert "wrote " in capsys.readouterr().out


def test_local_processes_match_serial_bit_for_bit(tmp_path: Path) -> None:
    images = [str(p) for p in _images(tmp_path / "in", 4)]
    settings = BakeSettings(ssao=SSAOParams(samples=4), backend="numpy",
                            maps=("ao", "composite", "normal"))
    serial = run_batch(images, settings, tmp_path / "serial", progress=False)
    jobs = run_batch(images, settings, tmp_path / "jobs", jobs=2, progress=False)
    assert len(serial.done) == len(jobs.done) == 4
    for path in sorted((tmp_path / "serial").rglob("*.png")):
        twin = tmp_path / "jobs" / path.relative_to(tmp_path / "serial")
        assert path.read_bytes() == twin.read_bytes()


def test_bad_batch_settings_are_one_line_errors() -> None:
    with pytest.raises(FuraoError, match="unknown map"):
        BakeSettings(maps=("bump",))
    with pytest.raises(FuraoError, match="bit depth"):
        BakeSettings(bits=12)
    with pytest.raises(FuraoError, match="not a valid template"):
        BakeSettings(name="{stem}/{mapp}.{ext}")
    with pytest.raises(FuraoError, match="jobs"):
        run_batch([None], BakeSettings(), "unused", jobs=0)


def test_single_corrupt_image_keeps_the_one_line_error(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    assert main(["render", str(tmp_path / "bad.png"), "-o", str(tmp_path / "o"), *FAST,
                 "--jobs", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("furao: error: cannot read image") and err.count("\n") == 1


def test_a_script_without_a_main_guard_is_told_why_its_workers_died(tmp_path: Path) -> None:
    """Spawned workers re-run a script's top level: a run_batch(jobs=2) there loses them."""
    import subprocess
    import sys

    _images(tmp_path, 2)
    script = tmp_path / "bake.py"
    script.write_text(
        "from furao import batch\n"
        "settings = batch.BakeSettings(maps=('ao',), backend='numpy')\n"
        "report = batch.run_batch(batch.find_images(['.']), settings, 'lib', jobs=2,\n"
        "                         progress=False)\n"
        "print('ERRORS', [o.error for o in report.failed])\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    run = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=240)
    line = next(t for t in run.stdout.splitlines() if t.startswith("ERRORS"))
    assert line.count('if __name__ == "__main__":') == 2
    assert not (tmp_path / "lib").exists() or not list((tmp_path / "lib").rglob("*.png"))


@pytest.mark.parametrize(("options", "match"), [
    ({"packs": (parse_pack("x.png=R:ao,G:height"),), "name": "{stem}/maps/{map}.{ext}"},
     r"'\{stem\}/maps/ao.png' must be a relative name with at most one sub-folder"),
    ({"packs": (parse_pack("packs/{stem}/orm.png=R:ao"),)},
     r"'packs/\{stem\}/orm.png' must be a relative name"),
    ({"packs": (parse_pack("{map}_x.png=R:ao"),)}, r"\(KeyError: 'map'\): a pack's name"),
    ({"packs": (parse_pack("{0}.png=R:ao"),)}, r"\{0\}.png' is not a valid file name"),
    ({"packs": (parse_pack("{stem.x}.png=R:ao"),)}, "AttributeError"),
    ({"cavity_scale": "4"}, "cavity scale = '4' is out of range"),
    ({"cavity_scale": 2000.0}, "cavity scale = 2000.0 is out of range"),
])
def test_file_names_and_options_are_checked_before_any_image(options: dict, match: str,
                                                             tmp_path: Path) -> None:
    with pytest.raises(FuraoError, match=match):
        BakeSettings(maps=("ao", "height"), **options)
    # through the CLI: one line, status 2, and no image rendered
    photos = tmp_path / "photos"
    photos.mkdir()
    for k in range(2):
        write_png(photos / f"i{k}.png", np.full((8, 8, 3), 0.5))
    args = ["render", str(photos), "-o", str(tmp_path / "out"), "--backend", "numpy",
            "--no-progress", "--outputs", "ao,height"]
    for pack in options.get("packs", ()):
        spec = ",".join(f"{c}:{s}" for c, s in pack.channels)
        args += ["--pack", f"{pack.filename}={spec}"]
    if "name" in options:
        args += ["--name", options["name"]]
    if isinstance(options.get("cavity_scale"), str):
        return  # the CLI reads a number
    if "cavity_scale" in options:
        args += ["--cavity-scale", str(options["cavity_scale"])]
    assert main(args) == 2
    assert not (tmp_path / "out").exists()


def test_an_input_replaced_by_an_older_file_is_baked_again(tmp_path: Path) -> None:
    """The bake record holds the input's size and time: ``cp -p`` of another photo over the
    input (older than the outputs) is not skipped as done."""
    photos, out = tmp_path / "photos", tmp_path / "out"
    photos.mkdir()
    first, other = photos / "a.png", tmp_path / "other.png"
    write_png(first, np.full((8, 12, 3), 0.2))
    write_png(photos / "b.png", np.full((8, 12, 3), 0.4))
    write_png(other, np.linspace(0, 1, 96 * 3).reshape(8, 12, 3))
    settings = BakeSettings(maps=("height",), backend="numpy")
    run_batch([first, photos / "b.png"], settings, out, progress=False)
    old = first.stat().st_mtime_ns - 10**9  # an older file, as cp -p keeps its time
    os.replace(other, first)
    os.utime(first, ns=(old, old))
    report = run_batch([first, photos / "b.png"], settings, out, progress=False)
    assert [Path(str(o.source)).name for o in report.done] == ["a.png"]
    assert [Path(s).name for s in report.skipped] == ["b.png"]
    expected = furao.render(furao.HeightMap.from_image(first), outputs="height",
                            backend="numpy").height
    np.testing.assert_allclose(read_image(out / "a" / "height.png") / 65535.0, expected,
                               atol=1 / 65535)


def test_settings_compare_by_value_also_across_processes() -> None:
    import pickle

    flow = np.zeros((4, 4, 3))
    a = BakeSettings(direction=furao.DirectionOptions(flow_map=flow))
    b = BakeSettings(direction=furao.DirectionOptions(flow_map=flow.copy()))
    assert a == b and hash(a) == hash(b) and pickle.loads(pickle.dumps(a)) == a
    flow[0, 0, 0] = 1.0  # the options hold their own copy
    assert a == b
    assert a != BakeSettings(direction=furao.DirectionOptions(flow_map=np.ones((4, 4, 3))))
    assert BakeSettings() == BakeSettings() and {BakeSettings(): 1}[BakeSettings()] == 1


def test_settings_values_and_packs_made_directly_are_checked() -> None:
    from furao.maps import Pack

    for bits in (8.0, True, "8"):
        with pytest.raises(FuraoError, match="bit depth .* must be 8 or 16"):
            BakeSettings(bits=bits)  # type: ignore[arg-type]
    with pytest.raises(FuraoError, match="make_tileable = 'no' is out of range"):
        BakeSettings(make_tileable="no")  # type: ignore[arg-type]
    with pytest.raises(FuraoError, match="packs must hold furao.maps.Pack"):
        BakeSettings(packs=("orm.png=R:ao",))  # type: ignore[arg-type]
    for channels, match in [((("R", "1"), ("G", "0")), "every channel is a constant"),
                            ((("R", "albedo"),), "albedo has 3 channels"),
                            ((("R", "ao"), ("R", "height")), "channel R is given twice"),
                            ((("Q", "ao"),), "bad channel Q:ao")]:
        with pytest.raises(FuraoError, match=match):
            Pack("c.png", channels)
    assert Pack("c.png", (("B", "height"), ("R", "ao"))) == parse_pack("c.png=R:ao,B:height")


def _settings(**changes: object) -> BakeSettings:
    base = BakeSettings(ssao=SSAOParams(steps=2), backend="numpy", maps=("ao", "height"))
    return dataclasses.replace(base, **changes)


def test_an_interrupted_local_batch_drops_the_images_not_started(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while a --jobs batch runs stops it after the images in flight: leaving the
    pool used to wait for every queued image, and the pool hands each worker its next image
    ahead of time, which the workers now leave undone."""
    import tqdm

    images = _images(tmp_path / "in", 16, size=12)

    def interrupt(self: object, n: int = 1) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(tqdm.tqdm, "update", interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_batch(images, _settings(), tmp_path / "out", jobs=2, progress=False)
    baked = [p for p in (tmp_path / "out").iterdir() if p.is_dir() and p.name[0] != "."]
    # the first image, one more that may have ended meanwhile, and the two in flight
    assert 1 <= len(baked) <= 4
    assert not list((tmp_path / "out").glob(".furao-set-*"))


def test_a_stopped_or_terminated_worker_starts_no_image() -> None:
    import multiprocessing
    import signal

    from furao import batch

    stop = multiprocessing.get_context("spawn").Event()
    batch._worker_init(stop)
    try:
        stop.set()
        outcome = batch._bake_in_worker("never-read.png", _settings(), "unused")
        assert outcome.error == batch.NOT_STARTED and not outcome.files
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        batch._STOP.clear()
    # SIGTERM's exception passes bake_one's error handling (so the worker ends)
    assert not issubclass(batch.WorkerTerminated, Exception)


def test_a_glob_into_the_output_folder_leaves_its_own_outputs_out(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from furao.batch import own_outputs

    lib = tmp_path / "lib"
    _images(lib / "cats", 2)
    flat = ["--name", "{stem}_{map}.{ext}", *FAST]
    glob_ = str(lib / "**" / "*.png")
    for outputs in ("ao,height", "ao", "ao"):  # a narrower rerun leaves height maps there
        assert main(["render", glob_, "-o", str(lib / "baked"), "--outputs", outputs,
                     *flat]) == 0
    names = sorted(p.name for p in (lib / "baked").iterdir() if p.name[0] != ".")
    assert names == ["img00_ao.png", "img00_height.png", "img01_ao.png", "img01_height.png"]
    assert "left out 4 file(s) that this output folder's bakes wrote" in capsys.readouterr().out
    settings = _settings(name="{stem}_{map}.{ext}", maps=("ao",))
    assert len(find_images([glob_], leave_out=own_outputs(lib / "baked", settings))) == 2
    # records of an earlier release list no files: the names the settings give are taken
    for record in (lib / "baked").glob(".*.bake.json"):
        data = json.loads(record.read_text())
        del data["outputs"]
        record.write_text(json.dumps(data))
    assert len(find_images([glob_], leave_out=own_outputs(lib / "baked", settings))) == 4
    # a file named itself is rendered, even an output; photos may live in the output folder
    assert main(["render", str(lib / "baked" / "img00_ao.png"), "-o", str(lib / "baked"),
                 "--name", "again_{map}.{ext}", "--outputs", "ao", *FAST]) == 0
    assert (lib / "baked" / "again_ao.png").is_file()
    for _ in range(2):
        assert main(["render", str(lib / "cats"), "-o", str(lib / "cats"), "--outputs", "ao",
                     *flat]) == 0
    assert not list((lib / "cats").glob("*_ao_ao.png"))


def test_another_folders_photo_of_the_same_name_size_and_time_is_baked(tmp_path: Path
                                                                       ) -> None:
    rng = np.random.default_rng(5)
    for shoot in ("a", "b"):
        write_png(tmp_path / shoot / "fur.png", rng.integers(0, 256, (16, 16, 3), np.uint8))
    stat = (tmp_path / "a" / "fur.png").stat()
    assert stat.st_size == (tmp_path / "b" / "fur.png").stat().st_size  # same size (raw PNG)
    os.utime(tmp_path / "b" / "fur.png", ns=(stat.st_atime_ns, stat.st_mtime_ns))
    first = run_batch([tmp_path / "a" / "fur.png"], _settings(), tmp_path / "out",
                      progress=False)
    second = run_batch([tmp_path / "b" / "fur.png"], _settings(), tmp_path / "out",
                       progress=False)
    assert len(first.done) == 1 and len(second.done) == 1 and not second.skipped


def test_inputs_are_each_file_once_and_hidden_files_are_left_out(tmp_path: Path) -> None:
    images = _images(tmp_path / "in", 2)
    (tmp_path / "in" / "._img00.png").write_bytes(b"\0\5\26\7 AppleDouble")
    same = [str(images[0]), str(images[0].absolute()), str(tmp_path / "in" / ".." / "in" /
                                                           images[0].name)]
    assert find_images(same) == [images[0]]
    assert find_images([str(tmp_path / "in")]) == images
    (tmp_path / "nested" / "inner").mkdir(parents=True)
    _images(tmp_path / "nested" / "inner", 1)
    with pytest.raises(FuraoError, match=r"its sub-folders are not searched: give '.*\*\*"):
        find_images([str(tmp_path / "nested")])


@pytest.mark.parametrize(("name", "fmt", "match"), [
    ("{stem}/{map}.png", "exr", r"gives 'photo/ao.png', not a .exr name for --format exr"),
    ("{stem}_{map}", "png", "not a .png name"),
    ("../{stem}_{map}.{ext}", "png", "must stay in the output folder: no '..'"),
])
def test_a_name_template_must_end_in_its_formats_extension(name: str, fmt: str,
                                                           match: str) -> None:
    with pytest.raises(FuraoError, match=match):
        _settings(name=name, format=fmt, maps=("ao",))
    _settings(name="{stem}/{map}.tiff", format="tiff")  # either TIFF spelling


def test_a_full_disk_stops_the_batch_after_the_first_image(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import furao.batch

    images = _images(tmp_path / "in", 5)

    def full(path: object, *args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(furao.batch, "write_map", full)
    report = run_batch(images, _settings(), tmp_path / "out", progress=False)
    assert len(report.failed) == 1 and len(report.not_started) == 4 and not report.ok
    text = report.summary()
    assert "stopped: the output storage is full; 4 image(s) not started" in text
    assert "no space left on the device" in text and text.count("failed: ") == 1
    # a failure line names the image once, and no reason is given for skipping nothing
    assert text.count(str(images[0])) == 1 and "skipped 0," in text


def test_cluster_options_are_checked_first_and_force_is_not_saved(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _images(tmp_path / "in", 2)
    assert main(["render", str(tmp_path / "in"), "-o", str(tmp_path / "o"), "--cluster",
                 "local:0", *FAST]) == 2
    assert "expected local:N with N >= 1" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "in"), "-o", str(tmp_path / "o"), "--cluster",
                 "local:2", "--jobs", "2", *FAST]) == 2
    assert "--jobs does not apply with --cluster" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    saved = tmp_path / "run.toml"
    assert main(["render", str(tmp_path / "in"), "-o", str(tmp_path / "o"), "--force",
                 "--save-config", str(saved), *FAST]) == 0
    assert "force" not in saved.read_text()


def test_the_digest_leaves_out_what_no_file_reads() -> None:
    """Shading edits do not rebake an AO-only library, nor do the same maps named in another
    order or twice; they do rebake a composite, a panel or a packed composite channel."""
    from furao.batch import settings_digest

    ao = BakeSettings(maps=("ao", "height"))
    brighter = dataclasses.replace(ao, phong=furao.PhongComposite(ka=0.9),
                                   normal_y="directx", cavity_scale=2.0)
    assert settings_digest(brighter) == settings_digest(ao)
    assert settings_digest(BakeSettings(maps=("height", "ao", "ao"))) == settings_digest(ao)
    for maps, packs in [(("composite",), ()), (("panel",), ()),
                        (("ao",), (parse_pack("p.png=R:composite.g"),))]:
        base = BakeSettings(maps=maps, packs=packs)
        assert settings_digest(dataclasses.replace(
            base, phong=furao.PhongComposite(ka=0.9))) != settings_digest(base)
    # the de-shading σ without albedo or composite; the SSAO but its relief without AO
    assert settings_digest(dataclasses.replace(ao, blur_sigma=5.0)) == settings_digest(ao)
    relief = BakeSettings(maps=("normal",))
    assert settings_digest(dataclasses.replace(relief, ssao=SSAOParams(radius="9%"))) == \
        settings_digest(relief)
    assert settings_digest(dataclasses.replace(relief, ssao=SSAOParams(height_scale=3.0))) != \
        settings_digest(relief)
    # options another estimator reads (the CLI refuses them as flags, a config may hold them)
    assert settings_digest(dataclasses.replace(ao, ssao=SSAOParams(samples=8))) == \
        settings_digest(ao)
    paper = dataclasses.replace(ao, ssao=SSAOParams(method="hemisphere"))
    assert settings_digest(dataclasses.replace(paper, ssao=SSAOParams(
        method="hemisphere", samples=8))) != settings_digest(paper)
    # at ka = 0 the composite reads no AO (its relief still shades it)
    flat = BakeSettings(maps=("composite",), phong=furao.PhongComposite(ka=0.0))
    assert settings_digest(dataclasses.replace(flat, ssao=SSAOParams(radius="9%", blur=4))) \
        == settings_digest(flat)
    assert settings_digest(dataclasses.replace(flat, ssao=SSAOParams(height_scale=3.0))) != \
        settings_digest(flat)
    normal = BakeSettings(maps=("normal", "cavity"))
    assert settings_digest(dataclasses.replace(normal, normal_y="directx")) != \
        settings_digest(normal)
    assert settings_digest(dataclasses.replace(normal, cavity_scale=2.0)) != \
        settings_digest(normal)


def test_dir_in_the_name_tells_same_stems_in_two_folders_apart(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for animal in ("cat", "dog"):
        _images(tmp_path / animal, 1)
    inputs = [str(tmp_path / "cat"), str(tmp_path / "dog")]
    assert main(["render", *inputs, "-o", str(tmp_path / "o"), "--outputs", "ao",
                 *FAST]) == 2
    assert "'{dir}_{stem}/{map}.{ext}'" in capsys.readouterr().err
    assert main(["render", *inputs, "-o", str(tmp_path / "o"), "--outputs", "ao",
                 "--name", "{dir}_{stem}/{map}.{ext}", "--pack", "{dir}/{stem}_p.png=R:ao",
                 *FAST]) == 0
    assert sorted(p.relative_to(tmp_path / "o").as_posix()
                  for p in (tmp_path / "o").rglob("*.png")) == [
        "cat/img00_p.png", "cat_img00/ao.png", "dog/img00_p.png", "dog_img00/ao.png"]


def test_dir_of_a_relative_parent_and_of_the_built_in_fur(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    from furao.batch import BUILTIN_DIR, output_names

    (tmp_path / "sub").mkdir()
    _images(tmp_path / "photos", 1)
    monkeypatch.chdir(tmp_path / "sub")
    settings = _settings(name="{dir}_{stem}/{map}.{ext}", maps=("ao",))
    report = run_batch(["../photos/img00.png"], settings, tmp_path / "o", progress=False)
    assert report.ok and (tmp_path / "o" / "photos_img00" / "ao.png").is_file()
    assert output_names(settings, "fur", BUILTIN_DIR)["ao"] == "built-in_fur/ao.png"
    assert run_batch([None], settings, tmp_path / "o", progress=False).ok
    assert (tmp_path / "o" / "built-in_fur" / "ao.png").is_file()


def test_a_packs_extension_survives_the_name_template() -> None:
    with pytest.raises(FuraoError,
                       match=r"--pack c.exr would be written as '{stem}/c.png' by --name"):
        _settings(name="{stem}/{map}.png", maps=("ao",), packs=(parse_pack("c.exr=R:ao"),))
    _settings(name="{stem}/{map}.{ext}", maps=("ao",), packs=(parse_pack("c.exr=R:ao"),))


def test_the_order_of_outputs_does_not_rebake_with_a_folder_per_map(tmp_path: Path) -> None:
    images = _images(tmp_path / "in", 2)
    runs = [run_batch(images, _settings(name="{map}/{stem}.{ext}", maps=maps),
                      tmp_path / "o", progress=False)
            for maps in (("ao", "height"), ("height", "ao"))]
    assert len(runs[0].done) == 2 and len(runs[1].skipped) == 2


def test_a_full_disk_found_making_the_set_folder_stops_the_batch(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import furao.io

    images = _images(tmp_path / "in", 4)

    def full(*args: object, **kwargs: object) -> str:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(furao.io.tempfile, "mkdtemp", full)
    report = run_batch(images, _settings(), tmp_path / "out", progress=False)
    assert len(report.failed) == 1 and len(report.not_started) == 3
    assert "no space left on the device" in (report.failed[0].error or "")

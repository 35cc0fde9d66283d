"""Presets and TOML config files for `furao render`."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from furao import SSAOParams
from furao.cli import main
from furao.io import write_png
from furao.presets import PRESETS, preset_fields, table_markdown
from furao.validation import FuraoError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

FAST = ["--backend", "numpy", "--size", "16", "--no-progress", "--outputs", "ao"]


def _saved(path: Path) -> dict[str, object]:
    return tomllib.loads(path.read_text())


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_api_presets_are_the_table(name: str) -> None:
    params = SSAOParams.preset(name)
    for key, value in PRESETS[name].fields.items():
        assert getattr(params, key) == value
    assert SSAOParams.preset(name, radius=5.0).radius == 5.0


def test_unknown_preset_is_an_error() -> None:
    with pytest.raises(FuraoError, match="unknown preset 'best'"):
        SSAOParams.preset("best")
    default = SSAOParams()
    assert all(getattr(default, k) == v for k, v in preset_fields("default").items())


def test_cli_preset_then_explicit_flags(tmp_path: Path) -> None:
    saved = tmp_path / "run.toml"
    assert main(["render", "-o", str(tmp_path / "o"), *FAST, "--preset", "draft",
                 "--save-config", str(saved)]) == 0
    options = _saved(saved)
    # the preset's own values are its name's: editing the preset line changes them
    assert options["preset"] == "draft"
    assert not {"method", "slices", "steps", "blur"} & set(options)
    assert main(["render", "-o", str(tmp_path / "o"), *FAST, "--preset", "draft",
                 "--steps", "4", "--save-config", str(saved)]) == 0
    options = _saved(saved)
    assert options["steps"] == 4 and "method" not in options  # only what differs is kept


def test_editing_a_saved_configs_preset_changes_the_run(tmp_path: Path) -> None:
    saved, again = tmp_path / "run.toml", tmp_path / "again.toml"
    assert main(["render", "-o", str(tmp_path / "a"), *FAST, "--preset", "draft",
                 "--save-config", str(saved)]) == 0
    saved.write_text(saved.read_text().replace('preset = "draft"', 'preset = "quality"'))
    assert main(["render", "--config", str(saved), "-o", str(tmp_path / "b"),
                 "--save-config", str(again)]) == 0
    assert _saved(again)["preset"] == "quality"
    # the quality preset's slices and steps, not the draft's, made the AO
    a = iio.imread(tmp_path / "a" / "ao.png")
    b = iio.imread(tmp_path / "b" / "ao.png")
    assert a.shape == b.shape and np.any(a != b)


def test_config_is_read_flags_override_it_and_a_saved_run_replays(tmp_path: Path) -> None:
    config = tmp_path / "bake.toml"
    config.write_text('preset = "quality"\nslices = 3\nheight-scale = 10.0\n'
                      'outputs = ["ao", "height"]\nlight = [0.1, -0.2, -1.0]\n')
    saved = tmp_path / "effective.toml"
    assert main(["render", "-o", str(tmp_path / "a"), "--backend", "numpy", "--size", "16",
                 "--no-progress", "--config", str(config), "--radius", "6",
                 "--save-config", str(saved)]) == 0
    options = _saved(saved)
    assert "method" not in options and "steps" not in options  # the preset's, by its name
    assert options["preset"] == "quality"
    assert options["slices"] == 3 and options["height-scale"] == 10.0  # the file's keys
    assert options["radius"] == 6.0  # the flag
    assert options["outputs"] == ["ao", "height"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()
                  if p.name[0] != ".") == ["ao.png", "height.png"]
    # the saved file alone (with another output folder) gives the same files
    assert main(["render", "--config", str(saved), "-o", str(tmp_path / "b")]) == 0
    for name in ("ao.png", "height.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


@pytest.mark.parametrize(("text", "message"), [
    ("samplez = 3", "unknown key 'samplez'"),
    ('samples = "many"', "bad value for key 'samples': expected an integer"),
    ("radius = true", "bad value for key 'radius': expected a single value, got True"),
    ('method = "foo"', "bad value for key 'method'"),
    ("make-tileable = 1", "bad value for key 'make-tileable': expected true or false"),
    ("light = [1, 2]", "bad value for key 'light'"),
    ('preset = "best"', "bad value for key 'preset'"),
    ("samples = ", "is not valid TOML"),
])
def test_bad_config_is_a_one_line_error_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str) -> None:
    config = tmp_path / "bad.toml"
    config.write_text(text + "\n")
    assert main(["render", "--config", str(config), "-o", str(tmp_path / "o"), *FAST]) == 2
    err = capsys.readouterr().err
    assert err.startswith("furao: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_missing_config_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", "--config", str(tmp_path / "none.toml")]) == 2
    assert "config file not found" in capsys.readouterr().err


def test_preset_table_reads_bench_error_rows() -> None:
    rows = [{"backend": "numpy", "radius": radius, **f, "rmse_mean": 0.25 + i,
             "rmse_std": 0.01, "ms_per_mp": 2.0}
            for radius in (12.0, 24.0)
            for i, f in enumerate(p.fields for p in PRESETS.values())]
    rows.append({**rows[1], "backend": "opencl:pocl", "rmse_mean": 9.0})  # another backend
    table = table_markdown({"rows": rows[1:]}, "numpy")
    lines = table.splitlines()
    assert "RMSE, R = 12 px" in lines[0] and len(lines) == 2 + len(PRESETS)
    assert "not measured" in lines[2] and "| 0.2500 ± 0.0100 |" in lines[2]  # R = 24 only
    assert "| 1.2500 ± 0.0100 |" in lines[3] and "9.0000" not in table


@pytest.mark.parametrize("line, key, field", [
    ("direction-sigma = -2.0", "direction-sigma", "DirectionOptions.sigma = -2.0"),
    ("direction-derivative-sigma = 1e-200", "direction-derivative-sigma",
     "DirectionOptions.derivative_sigma = 1e-200"),
    ("rotate = nan", "rotate", "DirectionOptions.rotation = nan"),
    ("flow-weight = 3.0", "flow-weight", "DirectionOptions.flow_weight = 3.0"),
    ("sigma = -3.0", "sigma", "HeightMap.blur_sigma = -3.0"),
    ('deshade = "retinex"\nillumination-sigma = 0.0', "illumination-sigma",
     "HeightMap.illumination_sigma = 0.0"),
    ("cavity-scale = 0.0", "cavity-scale", "cavity scale = 0.0 is out of range"),
    ('flow-map = "grey.png"', "flow-map", "the flow map must be H×W×C"),
])
def test_refused_direction_and_deshading_values_from_a_config_name_the_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str, key: str,
        field: str) -> None:
    config = tmp_path / "bake.toml"
    config.write_text(line.replace("grey.png", str(tmp_path / "grey.png")) + "\n")
    write_png(tmp_path / "grey.png", np.zeros((16, 16)))
    assert main(["render", "--config", str(config), "--outputs", "direction,ao",
                 "--size", "16", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{config}: bad value for key {key!r}: {field}" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("line, key, field", [
    ("jobs = 0", "jobs", "jobs = 0 is out of range"),
    ("max-pixels = 0", "max-pixels", "max_pixels = 0 is out of range"),
    ('cluster = "local:0"', "cluster", "--cluster 'local:0'"),
    ('name = "{stm}/{map}.{ext}"', "name", "is not a valid template"),
    ('pack = ["o.png=R:foo"]', "pack", "unknown source 'foo'"),
    ('comb = ["bad"]', "comb", "bad comb stroke 'bad'"),
    ('backend = "foo"', "backend", "unknown backend 'foo'"),
    ("size = 2", "size", "HeightMap.from_sample.size = 2 is out of range"),
    ('flow-map = "missing.png"\noutputs = ["direction"]', "flow-map",
     "the flow map: image file not found"),
    ('model = "missing.obj"', "model", "mesh file not found"),
])
def test_refused_batch_and_file_values_from_a_config_name_the_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str, key: str,
        field: str) -> None:
    """Values checked outside the typed API (batch, cluster, names, packs, files) are named
    by the file and key too, whatever their message starts with."""
    config = tmp_path / "bake.toml"
    config.write_text(line + "\n")
    write_png(tmp_path / "photo.png", np.full((16, 16, 3), 0.5))
    image = [] if key == "size" else [str(tmp_path / "photo.png")]
    assert main(["render", *image, "--config", str(config), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{config}: bad value for key {key!r}: " in err and field in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("line, typed, key, message", [
    ("size = 100", ["photo.png"], "size", "--size sets the built-in fur's size"),
    ("make-tileable = true", ["--edge", "clamp"], "make-tileable",
     "--make-tileable makes the texture wrap: drop --edge clamp"),
    ('specular = "kajiya-kay"\nks = 0.3', ["--ks", "0"], "specular",
     "--specular kajiya-kay draws the strand highlight at strength --ks, which is 0"),
])
def test_a_config_value_in_a_refused_combination_is_named_as_set_by_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str, typed: list[str],
        key: str, message: str) -> None:
    """A value that is fine alone but clashes with what was typed is not called bad: the
    error says the file set it."""
    config = tmp_path / "bake.toml"
    config.write_text(line + "\n")
    write_png(tmp_path / "photo.png", np.full((16, 16, 3), 0.5))
    typed = [str(tmp_path / t) if t.endswith(".png") else t for t in typed]
    assert main(["render", *typed, "--config", str(config), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{config} sets key {key!r}: {message}" in err and "bad value" not in err


def test_the_pixel_limit_from_the_environment_is_named_by_its_variable(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FURAO_MAX_PIXELS", "-5")
    assert main(["render", "--size", "16", "-o", str(tmp_path / "o")]) == 2
    assert "FURAO_MAX_PIXELS = '-5' is out of range" in capsys.readouterr().err


def test_a_refused_value_from_a_config_file_names_the_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bake.toml"
    config.write_text("radius = -1.0\nlight = [0.0, 0.0, 0.0]\n")
    assert main(["render", "--config", str(config), "--light", "0,0,-1",
                 "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{config}: bad value for key 'radius': SSAOParams.radius = -1.0" in err
    # the same option given as a flag is the flag's error, not the file's
    assert main(["render", "--config", str(config), "--radius", "-3", "--light", "0,0,-1",
                 "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bake.toml" not in err and "SSAOParams.radius = -3.0" in err


def test_the_docs_preset_table_is_the_stored_results_table() -> None:
    # docs/maps.md shows what `python -m furao.presets` makes of the stored sweep
    import json

    root = Path(__file__).resolve().parents[1]
    want = table_markdown(json.loads((root / "benchmarks/results/error.json").read_text()))
    doc = (root / "docs/maps.md").read_text()
    shown = doc.split("<!-- presets:table -->\n", 1)[1].split("\n<!-- /presets:table -->")[0]
    assert shown == want


def test_missing_config_file_is_one_line_for_a_folder_too(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]
                                                           ) -> None:
    assert main(["render", "--config", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"config file {tmp_path} is a folder" in err and err.count("\n") == 1


def test_preset_table_is_rewritten_between_its_markers(tmp_path: Path) -> None:
    from furao.presets import update_doc

    doc = tmp_path / "maps.md"
    doc.write_text("intro\n<!-- presets:table -->\nold\n<!-- /presets:table -->\nafter\n")
    update_doc(doc, "| new |")
    assert doc.read_text() == ("intro\n<!-- presets:table -->\n| new |\n"
                               "<!-- /presets:table -->\nafter\n")
    doc.write_text("no markers\n")
    with pytest.raises(FuraoError, match="markers"):
        update_doc(doc, "| new |")


def test_saved_frame_size_and_light_read_back(tmp_path: Path) -> None:
    import argparse

    from furao.cli import build_parser
    from furao.config import check_config

    parser = build_parser()
    render = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = render.choices["render"]
    values = check_config(command, {"size": [96, 64], "light": [0, 0, -1]}, "t.toml")
    assert values == {"size": (96, 64), "light": (0.0, 0.0, -1.0)}


def test_a_config_files_missing_input_names_the_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bake.toml"
    config.write_text('inputs = ["no-such-photos/"]\n')
    assert main(["render", "--config", str(config), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    missing = os.path.relpath(tmp_path / "no-such-photos")  # as one would type it from here
    assert f"{config}: key 'inputs': image file not found: {missing}" in err
    assert "relative to its folder" in err and err.count("\n") == 1


def _photos(folder: Path, *names: str) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(3)
    for name in names:
        write_png(folder / name, rng.integers(0, 256, (12, 14, 3), dtype=np.uint8))


def test_a_config_files_paths_are_relative_to_its_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    project = tmp_path / "shoot [2]"  # the folder's name is not read as a pattern
    _photos(project / "photos", "a.png", "b.png")
    (project / "bake.toml").write_text(
        'inputs = ["photos/*.png"]\noutdir = "baked"\nbackend = "numpy"\n'
        'outputs = ["ao"]\nno-progress = true\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["render", "--config", str(project / "bake.toml")]) == 0
    assert sorted(p.relative_to(project).as_posix() for p in (project / "baked").rglob("*.png")) \
        == ["baked/a/ao.png", "baked/b/ao.png"]
    assert not any(elsewhere.iterdir())


def test_a_config_files_home_and_absolute_paths_and_built_in_model(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from furao.cli import build_parser
    from furao.config import check_config

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    render = next(a for a in build_parser()._actions
                  if isinstance(a, argparse._SubParsersAction)).choices["render"]
    values = check_config(render, {"inputs": ["~/fur.png", "/abs/x.png", "y.png"],
                                   "outdir": "out", "model": "torus",
                                   "flow-map": "flow.png"}, "c.toml", tmp_path / "proj")
    here = os.path.relpath  # relative values stay relative, to the working folder now
    assert values == {"inputs": [str(tmp_path / "home" / "fur.png"), "/abs/x.png",
                                 here(tmp_path / "proj" / "y.png")],
                      "outdir": here(tmp_path / "proj" / "out"), "model": "torus",
                      "flow_map": here(tmp_path / "proj" / "flow.png")}
    mesh = check_config(render, {"model": "meshes/cat.obj"}, "c.toml", tmp_path / "proj")
    assert mesh == {"model": here(tmp_path / "proj" / "meshes" / "cat.obj")}


def test_save_config_writes_paths_relative_to_the_saved_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _photos(tmp_path / "photos", "a.png")
    monkeypatch.chdir(tmp_path)
    saved = Path("configs") / "run.toml"
    saved.parent.mkdir()
    assert main(["render", "photos/a.png", "-o", "out", "--backend", "numpy",
                 "--outputs", "ao", "--no-progress", "--save-config", str(saved)]) == 0
    options = _saved(saved)
    assert options["inputs"] == ["../photos/a.png"] and options["outdir"] == "../out"
    # read back from another working folder: the same input, the same output folder
    (tmp_path / "out" / "ao.png").rename(tmp_path / "first.png")
    monkeypatch.chdir(tmp_path / "photos")
    assert main(["render", "--config", str(tmp_path / saved)]) == 0
    assert (tmp_path / "out" / "ao.png").read_bytes() == (tmp_path / "first.png").read_bytes()


def test_a_config_read_by_its_absolute_path_saves_relative_paths(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Relative in, relative out: a copy of the project folder bakes its own photos."""
    project = tmp_path / "proj"
    _photos(project / "photos", "a.png")
    (project / "bake.toml").write_text('inputs = ["photos/*.png"]\noutdir = "out"\n'
                                       'backend = "numpy"\noutputs = ["ao"]\n')
    monkeypatch.chdir(tmp_path)
    assert main(["render", "--config", str(project / "bake.toml"), "--no-progress",
                 "--save-config", str(project / "saved.toml")]) == 0
    saved = _saved(project / "saved.toml")
    assert saved["inputs"] == ["photos/*.png"] and saved["outdir"] == "out"
    shutil.copytree(project, tmp_path / "copy")
    shutil.rmtree(tmp_path / "copy" / "out")
    assert main(["render", "--config", str(tmp_path / "copy" / "saved.toml"),
                 "--no-progress"]) == 0
    assert (tmp_path / "copy" / "out" / "a" / "ao.png").exists()


def test_a_config_saved_through_a_linked_folder_reads_back(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _photos(tmp_path / "photos", "a.png")
    (tmp_path / "elsewhere" / "presets").mkdir(parents=True)
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere" / "presets")
    monkeypatch.chdir(tmp_path)
    assert main(["render", "photos/a.png", "-o", "out", "--backend", "numpy", "--outputs",
                 "ao", "--save-config", "link/run.toml"]) == 0
    assert _saved(tmp_path / "link" / "run.toml")["inputs"] == ["../photos/a.png"]
    assert main(["render", "--config", "link/run.toml", "-o", "again"]) == 0
    assert (tmp_path / "again" / "ao.png").exists()


def test_bracketed_names_in_a_bracketed_folder_and_a_literal_tilde(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file that exists is that file, whatever its name, in a config's folder too; a
    folder literally named ~ (./~ on the command line) reads back as that folder, not the
    home folder, and ~ left unexpanded by the shell (--outdir=~/out) is the home folder."""
    shoot = tmp_path / "shoot [2]"
    _photos(shoot, "fur [1].png")  # read as a pattern it would match nothing
    (shoot / "bake.toml").write_text('inputs = ["fur [1].png"]\nbackend = "numpy"\n'
                                     'outputs = ["ao"]\noutdir = "out"\n')
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert main(["render", "--config", "shoot [2]/bake.toml"]) == 0
    assert (shoot / "out" / "ao.png").exists()
    assert main(["render", "shoot [2]/fur [1].png", "--backend", "numpy", "--outputs", "ao",
                 "--outdir=./~/out", "--save-config", "t.toml"]) == 0
    assert (tmp_path / "~" / "out" / "ao.png").exists()
    assert _saved(tmp_path / "t.toml")["outdir"] == "./~/out"
    assert main(["render", "--config", "t.toml", "--force"]) == 0
    assert not (tmp_path / "home").exists()
    (tmp_path / "sub").mkdir()  # saved as ../~/out, which reads back as ~/out from here
    assert main(["render", "shoot [2]/fur [1].png", "--backend", "numpy", "--outputs", "ao",
                 "--outdir=./~/out2", "--save-config", "sub/t.toml"]) == 0
    assert _saved(tmp_path / "sub" / "t.toml")["outdir"] == "../~/out2"
    (tmp_path / "~" / "out2" / "ao.png").unlink()
    assert main(["render", "--config", "sub/t.toml"]) == 0
    assert (tmp_path / "~" / "out2" / "ao.png").exists()
    (tmp_path / "~" / "inner").mkdir()  # a config inside the folder named ~
    (tmp_path / "~" / "inner" / "bake.toml").write_text(
        'inputs = ["../../shoot [2]/fur [1].png"]\nbackend = "numpy"\noutputs = ["ao"]\n'
        'outdir = "out"\n')
    assert main(["render", "--config", "./~/inner/bake.toml"]) == 0
    assert (tmp_path / "~" / "inner" / "out" / "ao.png").exists()
    assert not (tmp_path / "home").exists()
    assert main(["render", "shoot [2]/fur [1].png", "--backend", "numpy", "--outputs", "ao",
                 "--outdir=~/out", "--save-config", "home.toml"]) == 0
    assert (tmp_path / "home" / "out" / "ao.png").exists()
    assert _saved(tmp_path / "home.toml")["outdir"] == str(tmp_path / "home" / "out")

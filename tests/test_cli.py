"""`furao render` and `furao backends` end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from furao.cli import main
from furao.io import write_png

OUTPUTS = ("height.png", "ao.png", "albedo.png", "composite.png", "panel.png")


def test_render_builtin_sample_writes_every_file(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", "-o", str(tmp_path), "--size", "48", "--backend", "numpy",
                 "--steps", "4"]) == 0
    out = capsys.readouterr().out
    assert "backend numpy, 48×48 px" in out and "timings (ms)" in out and "run  ssao" in out
    for name in OUTPUTS:
        with Image.open(tmp_path / name) as im:
            im.verify()
    with Image.open(tmp_path / "height.png") as im:
        assert im.mode.startswith("I;16") and im.size == (48, 48)
        assert np.asarray(im).max() > 256  # really 16-bit data
    with Image.open(tmp_path / "composite.png") as im:
        assert im.mode == "RGB" and im.size == (48, 48)
    with Image.open(tmp_path / "panel.png") as im:
        assert im.width > 4 * 48


def test_render_a_file_with_alpha(tmp_path: Path) -> None:
    rgba = np.random.default_rng(1).integers(0, 256, (20, 30, 4), dtype=np.uint8)
    write_png(tmp_path / "in.png", rgba)
    assert main(["render", str(tmp_path / "in.png"), "-o", str(tmp_path / "o"),
                 "--backend", "numpy", "--samples", "4", "--method", "sao"]) == 0
    with Image.open(tmp_path / "o" / "ao.png") as im:
        assert im.size == (30, 20)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["render", "{tmp}/missing.png"], "image file not found"),
        (["render", "{tmp}/corrupt.png"], "cannot read image"),
        (["render", "--radius", "-1"], "SSAOParams.radius = -1.0 is out of range"),
        (["render", "--samples", "0"], "SSAOParams.samples = 0"),
        (["render", "--backend", "nope"], "unknown backend 'nope'"),
        (["render", "--sigma", "-2"], "blur_sigma = -2.0"),
        (["render", "--light", "0,0,0"], "light_dir"),
        (["render", "--radius", "-5px"], "SSAOParams.radius = -5.0 is out of range"),
        (["render", "--model", "sphere", "--outputs", "ao", "--format", "exr"],
         "--outputs, --format do not apply with --model"),
        (["render", "--make-tileable", "--edge", "clamp"], "drop --edge clamp"),
        (["render", "--format", "tiff", "--bit-depth", "16"], "--bit-depth is for PNG maps"),
        (["render", "--deshade-height"], "give --deshade retinex"),
        (["render", "--cluster", "foo"], "--cluster foo: cannot reach a Dask scheduler"),
        (["render", "--comb", "abc"], "bad comb stroke 'abc': point 'abc' is not X,Y"),
        (["render", "{tmp}/empty.png"], "the file is empty"),
        (["render", "--deshade", "retinex", "--illumination-sigma", "0"], "illumination_sigma"),
        (["render", "--direction-sigma", "-1"], "sigma"),
        (["render", "--comb", "10,10"], "a single-point stroke needs an angle"),
        (["render", "--cavity-scale", "0"], "cavity scale = 0.0 is out of range"),
        (["render", "--name", "{bogus}", "--outputs", "ao"], "is not a valid template"),
        (["render", "--pack", "orm.png=R:foo"], "foo"),
        (["render", "--jobs", "0"], "jobs = 0 is out of range"),
        (["render", "--backend", "warp:cpu", "--precision", "float64"], "float64"),
        (["render", "{tmp}/folder", "--sigma", "-1"], "blur_sigma = -1.0"),
        (["render", "{tmp}/folder", "--backend", "bogus"], "unknown backend 'bogus'"),
        (["render", "--outputs=", "--ks", "0.5"], "no outputs: name at least one map"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  args: list[str], message: str) -> None:
    (tmp_path / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    (tmp_path / "empty.png").write_bytes(b"")
    _images_in(tmp_path / "folder")
    outdir = tmp_path / "out"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args] + ["-o", str(outdir)]
    argv += ["--save-config", str(tmp_path / "saved.toml")]
    if not any(a.startswith("{tmp}") for a in args):  # --size is the built-in fur's
        argv += ["--size", "16"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("furao: error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not outdir.exists() and not (tmp_path / "saved.toml").exists()


def _images_in(folder: Path) -> None:
    folder.mkdir()
    for k in range(2):
        write_png(folder / f"p{k}.png", np.full((8, 8, 3), 40 * k, np.uint8))


def test_debug_shows_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--debug", "render", str(tmp_path / "missing.png")]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_backends_lists_numpy(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["backends"]) == 0
    out = capsys.readouterr().out
    assert "numpy" in out and "available" in out and "default:" in out
    # the usable ones fastest first: the first listed is the default
    first = out.splitlines()[0].split()[0]
    assert out.splitlines()[-1] == f"default: {first}"


def test_backends_shows_an_unknown_default_as_none(capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FURAO_BACKEND", "bogus")
    assert main(["backends"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("default: none (unknown backend 'bogus' (from FURAO_BACKEND)")


def test_a_value_with_a_leading_minus_is_read_as_a_value(tmp_path: Path) -> None:
    """The default light, given on the command line as it is printed, renders the same."""
    common = ["--size", "16", "--backend", "numpy", "--steps", "2", "--outputs", "composite"]
    assert main(["render", "-o", str(tmp_path / "given"), "--light", "-0.35,-0.45,-0.82",
                 *common]) == 0
    assert main(["render", "-o", str(tmp_path / "default"), *common]) == 0
    with Image.open(tmp_path / "given" / "composite.png") as a, \
            Image.open(tmp_path / "default" / "composite.png") as b:
        assert np.array_equal(np.asarray(a), np.asarray(b))
    with Image.open(tmp_path / "given" / "composite.png") as a:  # not the flipped light
        assert main(["render", "-o", str(tmp_path / "flipped"), "--light", "0.35,0.45,-0.82",
                     *common]) == 0
        with Image.open(tmp_path / "flipped" / "composite.png") as c:
            assert not np.array_equal(np.asarray(a), np.asarray(c))


@pytest.mark.parametrize(("option", "message"), [
    (["--outputs", "ao,foo"], "argument --outputs: unknown map(s) foo"),
    (["--radius", "abc"], "argument --radius: length 'abc'"),
    (["--method", "nope"], "argument --method: invalid choice"),
])
def test_a_refused_option_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      option: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["render", "-o", str(tmp_path / "out"), *option])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("furao render: error: ") and message in err
    assert err.count("\n") == 1 and "usage:" not in err
    assert not (tmp_path / "out").exists()


def test_a_map_format_without_its_package_is_refused_before_computing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "OpenEXR", None)  # import OpenEXR → ImportError
    assert main(["render", "--size", "16", "--backend", "numpy", "--format", "exr",
                 "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "EXR output needs the OpenEXR package" in err and "timings" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("argv", "dest", "home_path"), [
    (["render", "--outdir=~/out"], "outdir", "out"),
    (["render", "~/photos/a.png"], "inputs", ["photos/a.png"]),
    (["render", "--model=~/cat.obj"], "model", "cat.obj"),
    (["render", "--flow-map=~/flow.png"], "flow_map", "flow.png"),
    (["render", "--config=~/bake.toml"], "config", "bake.toml"),
    (["render", "--save-config=~/run.toml"], "save_config", "run.toml"),
    (["view", "~/a.png", "--outdir=~/out", "--model=~/cat.obj"], "outdir", "out"),
    (["bench", "table", "--out=~/results"], "out", "results"),
])
def test_a_tilde_the_shell_left_is_the_home_folder(argv, dest, home_path, monkeypatch):
    from furao.cli import build_parser

    monkeypatch.setenv("HOME", "/home/artist")
    value = getattr(build_parser().parse_args(argv), dest)
    expected = ([f"/home/artist/{p}" for p in home_path] if isinstance(home_path, list)
                else f"/home/artist/{home_path}")
    assert (str(value) if dest == "out" else value) == expected
    assert build_parser().parse_args(["render", "--outdir=./~/out"]).outdir == "./~/out"


def test_the_maintainer_scripts_read_a_tilde_as_home(tmp_path, monkeypatch, capsys):
    import shutil

    from furao import presets
    from furao.bench import path_arg

    monkeypatch.setenv("HOME", str(tmp_path))
    shutil.copy(Path(__file__).parents[1] / "benchmarks" / "results" / "error.json", tmp_path)
    assert presets.main(["~/error.json"]) == 0
    assert "| draft |" in capsys.readouterr().out
    assert path_arg("~/results") == tmp_path / "results"

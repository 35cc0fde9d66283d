"""The Python examples in README.md and docs/ run as printed.

Each example is taken from the Markdown file itself and run in a folder holding the files
it names (``fur.jpg``, ``photo.jpg``, ``photos/``); examples on CUDA (Warp, PyTorch) run
where a CUDA device is. Where an example asks for a Full HD scene on CUDA, the
substitutions below say what is changed, and each must still match the text, so an edited
example cannot go untested unnoticed. The checks compare the results with the same calls made here.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest

import furao
from furao import samples
from furao.cli import attach_negative_values, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
DOCS = ["README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))]


def python_blocks(doc: str) -> list[str]:
    """The ```python blocks of ``doc`` (a path relative to the repository), in order."""
    return FENCE.findall((ROOT / doc).read_text(encoding="utf-8"))


def _inputs() -> dict[str, Any]:
    """Names that the backend walk-through in docs/api.md uses without defining them."""
    rng = np.random.default_rng(7)
    image = samples.fur((12, 16)).image
    return {
        "image": image, "rgb_linear": furao.colour.srgb_decode(image / 255.0),
        "x": rng.random((12, 16)), "sigma": 1.5, "lstar": 100.0 * rng.random((12, 16)),
        "lstar_blurred": 100.0 * rng.random((12, 16)), "ab": rng.normal(0, 20, (12, 16, 2)),
        "height": rng.random((12, 16)), "height_scale": 4.0,
        "params": furao.SSAOParams(samples=8, radius=3.0), "albedo": rng.random((12, 16, 3)),
        "ao": rng.random((12, 16)), "phong": furao.PhongComposite(),
        "texture": rng.random((8, 8, 3)), "uv": rng.random((12, 16, 2)),
    }


def _check_render(ns: dict[str, Any]) -> None:
    res = ns["res"]
    hm = furao.HeightMap.from_image("fur.jpg", blur_sigma=2.0)
    again = furao.render(hm, ssao=ns["ssao"], phong=ns["phong"], outputs=("ao", "composite"),
                         backend="numpy")
    assert res.ao.shape == hm.shape and res.composite.shape == (*hm.shape, 3)
    np.testing.assert_array_equal(res.ao, again.ao)
    np.testing.assert_array_equal(res.composite, again.composite)
    assert 0.0 < res.ao.mean() < 1.0


def _check_walkthrough(ns: dict[str, Any]) -> None:
    depth, normals = ns["depth"], ns["normals"]
    assert depth.shape == (12, 16) and normals.shape == (12, 16, 3)
    relief = depth + 4.0 * ns["height"]  # z0 − s·h with s = 4
    np.testing.assert_allclose(relief, relief[0, 0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-12)


def _check_output_set(ns: dict[str, Any]) -> None:
    assert sorted(p.name for p in Path("out").iterdir()) == ["ao.png", "composite.png"]
    np.testing.assert_array_equal(iio.imread("out/ao.png"), np.rint(ns["ao"] * 255))


def _check_maps(ns: dict[str, Any]) -> None:
    report = ns["report"]
    assert not report.failed and len(report.done) == 2, report.summary()
    for name in ("a", "b"):
        assert {p.name for p in Path("library", name).iterdir()
                if not p.name.startswith(".")} == {"ao.png", "normal.png", "orm.png"}
    assert ns["normal"].shape == (*iio.imread("photo.jpg").shape[:2], 3)
    assert Path("normal.exr").is_file()
    assert 0.0 <= ns["normal"].min() and ns["normal"].max() <= 1.0


def _check_scene(ns: dict[str, Any]) -> None:
    res, frames = ns["res"], ns["frames"]
    assert res.composite.shape == (36, 64, 3) and res.ao.shape == (36, 64)
    assert len(frames) == 2
    np.testing.assert_allclose(frames[0].composite, res.composite, atol=1e-4)


def _check_opencl(ns: dict[str, Any]) -> None:
    reference = furao.backends.get("numpy")
    depth, normals = reference.texture_surface(reference.height(reference.lstar(ns["image"])),
                                               10.0)
    np.testing.assert_allclose(ns["ao"], reference.ssao(depth, normals, furao.SSAOParams()),
                               atol=2e-3)


def _check_device_ao(ns: dict[str, Any]) -> None:
    """The device-array walk-through on CUDA gives the NumPy reference's AO."""
    reference = furao.backends.get("numpy")
    depth, normals = reference.texture_surface(reference.height(reference.lstar(ns["image"])),
                                               10.0)
    expected = reference.ssao(depth, normals, furao.SSAOParams())
    assert ns["ao"].shape == expected.shape
    difference = np.abs(ns["ao"] - expected)
    assert difference.mean() < 1e-3 and difference.max() < 0.05


def _torch_inputs() -> dict[str, Any]:
    torch = pytest.importorskip("torch")
    normals = np.zeros((1080, 1920, 3), np.float32)
    normals[..., 2] = -1.0  # facing the camera
    return {"b": furao.backends.get("warp:cuda:0"),
            "normals_tensor": torch.tensor(normals, device="cuda")}


def _check_torch(ns: dict[str, Any]) -> None:
    """PyTorch tensors on CUDA are read in place: the AO is the NumPy reference's of the
    same depth."""
    depth = ns["depth"].cpu().numpy()
    normals = ns["normals_tensor"].cpu().numpy()
    reference = furao.backends.get("numpy")
    expected = reference.ssao(depth, normals, furao.SSAOParams())
    ao = ns["b"].impl.to_numpy(ns["ao"])
    assert ao.shape == (1080, 1920) and np.all((ao >= 0) & (ao <= 1))
    assert np.abs(ao - expected).mean() < 1e-3


@dataclass(frozen=True)
class Example:
    doc: str
    index: int
    check: Callable[[dict[str, Any]], None]
    replace: dict[str, str] = field(default_factory=dict)
    """Text in the example → what runs instead (each must occur in the example)."""
    prelude: Callable[[], dict[str, Any]] | None = None
    needs: str | None = None
    """A backend the example cannot run without."""


EXAMPLES = [
    Example("README.md", 0, _check_render),
    Example("docs/api.md", 0, _check_render),
    Example("docs/api.md", 1, _check_walkthrough, prelude=_inputs,
            needs="warp:cpu"),  # backends.check("warp:cpu", ...) is one of its lines
    Example("docs/api.md", 2, _check_scene, replace={
        'backend="warp:cuda:0"': 'backend="numpy"',
        "width=1920, height=1080": "width=64, height=36", "frames=36": "frames=2",
        "from furao import scene\n": "from furao import scene\n"
                                     "hm = furao.HeightMap.from_sample(24)\n"
                                     "ssao = furao.SSAOParams(samples=8)\n"
                                     "phong = furao.PhongComposite()\n"}),
    Example("docs/api.md", 3, _check_output_set, prelude=lambda: {
        "ao": np.linspace(0, 1, 12)[None, :].repeat(4, 0),
        "rgb": np.full((4, 12, 3), 0.5)}),
    Example("docs/api.md", 4, _check_maps, replace={"jobs=2": "jobs=1"}),
    Example("docs/scenes.md", 0, _check_scene, replace={
        "from_sample(512)": "from_sample(24)", 'backend="warp:cuda:0"': 'backend="numpy"',
        "width=1920, height=1080": "width=64, height=36",
        "render_turntable(fur, scene, 36)": "render_turntable(fur, scene, 2)"}),
    Example("docs/backends.md", 0, _check_device_ao, prelude=_inputs, needs="warp:cuda:0"),
    Example("docs/backends.md", 1, _check_torch, prelude=_torch_inputs, needs="warp:cuda:0"),
    Example("docs/backends.md", 2, _check_opencl, prelude=_inputs, needs="opencl:pocl"),
]


def test_every_example_is_run() -> None:
    listed = {(e.doc, e.index) for e in EXAMPLES}
    found = {(doc, i) for doc in DOCS for i in range(len(python_blocks(doc)))}
    assert found == listed


def _write_inputs(folder: Path) -> None:
    image = samples.fur((24, 32)).image
    for name in ("fur.jpg", "photo.jpg"):
        iio.imwrite(folder / name, image, quality=95)
    (folder / "photos").mkdir()
    iio.imwrite(folder / "photos/a.png", image)
    iio.imwrite(folder / "photos/b.png", samples.fur((24, 32), seed=1).image)


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: f"{e.doc}[{e.index}]"
                         + (f"-{e.needs}" if e.needs else ""))
def test_example_runs(example: Example, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if example.needs and example.needs not in furao.backends.available():
        pytest.skip(f"needs {example.needs}")
    code = python_blocks(example.doc)[example.index]
    for old, new in example.replace.items():
        assert old in code, f"{example.doc}: the example no longer holds {old!r}"
        code = code.replace(old, new)
    _write_inputs(tmp_path)
    monkeypatch.chdir(tmp_path)
    ns: dict[str, Any] = {"__name__": "__main__", "furao": furao}
    if example.prelude is not None:
        ns |= example.prelude()
    exec(compile(code, f"{example.doc}[{example.index}]", "exec"), ns)
    example.check(ns)


SHELL_FENCE = re.compile(r"^[ \t]*```(?:bash|sh|console)\n(.*?)^[ \t]*```", re.S | re.M)


def furao_commands(doc: str) -> list[list[str]]:
    """The ``furao …`` command lines of ``doc``'s shell blocks, as argument lists (line
    continuations joined, comments dropped); synopses with ``[optional]`` parts are left out."""
    commands = []
    for block in SHELL_FENCE.findall((ROOT / doc).read_text(encoding="utf-8")):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["furao"] and "[" not in line.split("#")[0]:
                commands.append(words[1:])
    return commands



@pytest.mark.parametrize("doc", DOCS)
def test_command_lines_parse(doc: str) -> None:
    parser = build_parser()
    for words in furao_commands(doc):
        args = parser.parse_args(attach_negative_values(words))
        assert callable(args.run), words


def test_batch_commands_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """README's bake and docs/maps.md's command lines, in order, on three small photos (the
    cluster lines need a scheduler and are left out)."""
    _write_inputs(tmp_path)
    (tmp_path / "more").mkdir()
    iio.imwrite(tmp_path / "more/c.jpg", samples.fur((24, 32), seed=2).image, quality=95)
    monkeypatch.chdir(tmp_path)
    lines = furao_commands("README.md") + furao_commands("docs/maps.md")
    lines = [w for w in lines if "--cluster" not in w]
    assert len(lines) == 8
    for words in lines:
        assert main([*words, "--no-progress"]) == 0, words
    for stem in "abc":
        assert (tmp_path / f"library/{stem}_orm.png").is_file()
        assert {"ao.png", "normal.png"} <= {p.name for p in (tmp_path / "library" / stem).iterdir()}
    assert (tmp_path / "library/a/normal.exr").is_file()
    np.testing.assert_array_equal(iio.imread("library/a/ao.png"), iio.imread("other/a/ao.png"))

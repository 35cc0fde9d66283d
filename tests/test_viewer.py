"""furao view: settings checks, what each change recomputes (against fresh renders), saving,
the server's origin rules and latest-wins, and the page in headless Chromium."""

from __future__ import annotations

import io
import json
import struct
import tempfile
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import furao
from furao.cli import build_parser, main
from furao.config import read_config
from furao.io import read_image

for _module in ("starlette", "uvicorn", "websockets"):
    pytest.importorskip(_module, reason=f"the viewer needs {_module}: pip install 'furao[viewer]'")

from furao.viewer.command import background, build_config  # noqa: E402
from furao.viewer.save import PRESET_NAME, save_maps, save_preset  # noqa: E402
from furao.viewer.session import LiveSession, encode_jpeg, to_uint8  # noqa: E402
from furao.viewer.settings import Settings  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
SIDE = 40
#: The files ``furao render`` writes for one image.
RENDER_FILES = ["albedo.png", "ao.png", "cavity.png", "composite.png", "height.png",
                "normal.png", "panel.png"]


def _config(outdir: Path, *extra: str):
    args = build_parser().parse_args(["view", "--backend", "numpy", "--size", str(SIDE),
                                      "--samples", "8", "--no-browser", "-o", str(outdir),
                                      *extra])
    return build_config(args)


def test_view_options_set_the_first_frame_and_size_is_the_built_in_furs(tmp_path):
    config = _config(tmp_path, "--method", "horizon", "--slices", "3", "--steps", "5")
    a = config.initial.ssao
    assert (a.method, a.slices, a.steps) == ("horizon", 3, 5)
    photo = tmp_path / "photo.png"
    Image.fromarray(np.full((8, 8, 3), 128, np.uint8)).save(photo)
    args = build_parser().parse_args(["view", str(photo), "--size", "64", "--no-browser"])
    with pytest.raises(furao.FuraoError, match="--size sets the built-in fur's size"):
        build_config(args)
    # Save writes into -o: a file there is refused at start, not at the first save
    with pytest.raises(furao.FuraoError, match="exists and is not a folder"):
        _config(photo)
    with pytest.raises(furao.FuraoError, match="--uv-projection does not apply without "
                       "--model"):
        _config(tmp_path / "o", "--uv-projection", "box")
    # the built-in sphere has its own UVs: its preset would be refused by furao render
    with pytest.raises(furao.FuraoError, match="--uv-projection box does not apply: sphere"):
        _config(tmp_path / "o", "--model", "sphere", "--uv-projection", "box")


def test_a_preset_of_kajiya_kay_at_ks_0_renders_with_the_cli(tmp_path):
    """The viewer's specular model and ks are separate controls: a preset of Kajiya–Kay at
    ks 0 (no highlight) leaves the model out, which furao render would refuse at ks 0."""
    config = _config(tmp_path / "view")
    s = config.initial.apply({"specular": "kajiya-kay"})
    assert s.phong.ks == 0.0
    preset = save_preset(config.source, s, config.outdir)
    assert "specular" not in read_config(preset) or read_config(preset)["specular"] == "phong"
    assert main(["render", "--config", str(preset), "--outputs", "composite",
                 "-o", str(tmp_path / "cli")]) == 0


def _ran(result) -> set[str]:
    return {s.name for s in result.plan.stages if s.runs} - {"download"}


@pytest.fixture()
def session() -> Iterator[tuple[LiveSession, Settings, furao.HeightMap]]:
    hm = furao.HeightMap.from_sample(SIDE, 0, edge="wrap")
    live = LiveSession(hm, furao.backends.get("numpy"))
    yield live, live.defaults(furao.SSAOParams(samples=8)), hm


# -- settings --------------------------------------------------------------------------------

@pytest.mark.parametrize(("changes", "message"), [
    ({"radius": 0}, "SSAOParams.radius = 0 is out of range"),
    ({"samples": 2.5}, "SSAOParams.samples"),
    ({"light": [0, 0, 0]}, "PhongComposite.light_dir"),
    ({"sigma": -1}, "view.sigma"),
    ({"sigma": 0.0005}, "view.sigma = 0.0005 is out of range: must be 0 or >= 0.001"),
    ({"edge": "mirror"}, "view.edge"),
    ({"pitch": 90}, "view.pitch"),
    ({"invert": 1}, "view.invert"),
    ({"display": "depth"}, "view.display"),
    ({"path": "/etc/passwd"}, "unknown control(s) 'path'"),
])
def test_settings_refuse_bad_values(changes, message):
    before = Settings()
    with pytest.raises((ValueError, furao.FuraoError), match=message.replace("(", r"\(")
                       .replace(")", r"\)")):
        before.apply(changes)
    assert before == Settings()


def test_settings_apply_builds_the_typed_objects():
    s = Settings().apply({"radius": 5, "ka": 0.2, "light": [0, 0, -2], "sigma": 1})
    assert s.ssao.radius == 5.0 and s.phong.ka == 0.2 and s.sigma == 1.0
    assert s.phong.light_dir == (0.0, 0.0, -1.0)
    assert s.values()["light"] == [0.0, 0.0, -1.0]


def _refused(*args):
    raise PermissionError(1, "Operation not permitted")


@pytest.mark.parametrize("shape", [(37, 53, 3), (24, 31)])
@pytest.mark.parametrize("memfd", ["used", "missing", "refused"])
def test_frames_encode_as_pillows_jpeg_with_or_without_an_in_memory_file(shape, memfd,
                                                                          monkeypatch):
    import os

    picture = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(picture).save(buffer, format="JPEG", quality=90, subsampling=0)
    if memfd == "missing":
        monkeypatch.delattr(os, "memfd_create", raising=False)
    elif not hasattr(os, "memfd_create"):
        pytest.skip("no memfd_create on this platform")
    elif memfd == "refused":
        monkeypatch.setattr(os, "memfd_create", _refused)
    jpeg = encode_jpeg(picture)
    assert jpeg == buffer.getvalue()
    decoded = np.asarray(Image.open(io.BytesIO(jpeg))).astype(int)
    assert decoded.shape == shape and np.abs(decoded - picture).mean() < 12


# -- only what changed is recomputed, and the frame equals a fresh render -----------------------

@pytest.mark.parametrize(("changes", "stages"), [
    ({"light": [0.3, -0.2, -0.9]}, {"composite"}),
    ({"ka": 0.9, "ks": 0.4, "shininess": 8}, {"composite"}),
    ({"sigma": 4.0}, {"blur", "albedo", "composite"}),
    ({"radius": 5.0}, {"ssao", "composite"}),
    ({"slices": 2, "steps": 4}, {"ssao", "composite"}),
    ({"method": "sao", "samples": 6}, {"ssao", "composite"}),
    ({"blur": 4}, {"ssao", "denoise", "composite"}),
    ({"height_scale": 10.0}, {"surface", "ssao", "composite"}),
    ({"edge": "clamp"}, {"blur", "albedo", "surface", "ssao", "composite"}),
    ({"invert": True}, {"height", "surface", "ssao", "composite"}),
])
def test_a_change_reruns_only_its_stages(session, changes, stages):
    live, s0, hm = session
    first, _ = live.result(s0, ("composite",))
    assert "ssao" in _ran(first)
    s1 = s0.apply(changes)
    result, _ = live.result(s1, ("composite",))
    assert _ran(result) == stages
    fresh_hm = hm.with_options(blur_sigma=s1.sigma, invert=s1.invert, normalize=s1.normalize,
                               edge=s1.edge)
    fresh = furao.render(fresh_hm, s1.ssao, s1.phong, outputs="composite", backend="numpy")
    np.testing.assert_allclose(result.composite, fresh.composite, rtol=0, atol=1e-6)


def test_going_back_reuses_nothing_stale(session):
    live, s0, hm = session
    live.result(s0, ("composite",))
    live.result(s0.apply({"sigma": 0.0}), ("composite",))
    back, _ = live.result(s0, ("composite",))
    fresh = furao.render(hm.with_options(), s0.ssao, s0.phong, outputs="composite",
                         backend="numpy")
    np.testing.assert_allclose(back.composite, fresh.composite, rtol=0, atol=1e-6)


# an AO change that fails keeps the last good frame's surface and AO; a surface change holds
# no old surface beside the new one (memory), so after it fails the surface is made again
@pytest.mark.parametrize(("change", "after"), [
    ({"radius": 5.0}, {"composite"}),
    ({"height_scale": 5.0}, {"surface", "ssao", "composite"}),
])
def test_a_failed_frame_leaves_nothing_stale(session, monkeypatch, change, after):
    live, s0, hm = session
    live.result(s0, ("composite",))
    s1 = s0.apply(change)
    impl = live.backend.impl
    ssao = impl.ssao

    def failing(*args, **kwargs):
        raise MemoryError("out of device memory")

    monkeypatch.setattr(impl, "ssao", failing)
    with pytest.raises(furao.FuraoError, match="out of memory"):  # made one line by render
        live.result(s1, ("composite",))  # its surface was made before SSAO failed
    monkeypatch.setattr(impl, "ssao", ssao)
    s2 = s0.apply({"light": [0.3, -0.2, -0.9]})
    again, _ = live.result(s2, ("composite",))
    assert _ran(again) == after
    fresh = furao.render(hm, s2.ssao, s2.phong, outputs="composite", backend="numpy")
    np.testing.assert_allclose(again.composite, fresh.composite, rtol=0, atol=1e-6)
    failed, _ = live.result(s1, ("composite",))  # and the failed settings render in full
    assert {"ssao"} <= _ran(failed)
    fresh = furao.render(hm, s1.ssao, s1.phong, outputs="composite", backend="numpy")
    np.testing.assert_allclose(failed.composite, fresh.composite, rtol=0, atol=1e-6)


def _holed_texture() -> furao.HeightMap:
    """Noise with a bright left and a dark right border, holes on the left border and in the
    middle: wrap and clamp fill the border holes from different sides."""
    rng = np.random.default_rng(0)
    image = np.ones((SIDE, SIDE, 4), np.float32)
    image[..., :3] = rng.random((SIDE, SIDE, 3))
    image[:, :3, :3], image[:, -3:, :3] = 1.0, 0.0
    image[:, :2, 3] = 0.0
    image[14:26, 14:26, 3] = 0.0
    return furao.HeightMap.from_array(image, edge="clamp")


@pytest.mark.parametrize(("changes", "stages"), [
    ({"edge": "wrap"}, {"upload", "lab", "height", "blur", "albedo", "surface", "ssao",
                        "composite"}),
    ({"radius": 12.0}, {"surface", "ssao", "composite"}),
    ({"ka": 0.2}, {"composite"}),
])
@pytest.mark.parametrize("method", ["horizon", "hemisphere", "sao"])
def test_with_holes_edge_and_radius_changes_equal_fresh_renders(changes, stages, method):
    # holes take their L* under the edge mode, and sit at a depth set from the radius
    hm = _holed_texture()
    live = LiveSession(hm, furao.backends.get("numpy"))
    s0 = live.defaults(furao.SSAOParams(method=method, samples=8, radius=0.5,
                                        height_scale=6.0))
    live.result(s0, ("height", "composite"))
    s1 = s0.apply(changes)
    result, _ = live.result(s1, ("height", "ao", "composite"))
    assert _ran(result) == stages
    fresh = furao.render(hm.with_options(edge=s1.edge), s1.ssao, s1.phong,
                         outputs=("height", "ao", "composite"), backend="numpy")
    for name in ("height", "ao", "composite"):
        np.testing.assert_allclose(result.outputs[name], fresh.outputs[name], rtol=0,
                                   atol=1e-6, err_msg=name)


def test_model_orbit_recasts_and_light_does_not():
    pytest.importorskip("warp")
    from furao.scene.mesh import model
    from furao.scene.view import Scene
    from furao.viewer.settings import camera_direction

    hm = furao.HeightMap.from_sample(32, 0)
    mesh = model("sphere")
    live = LiveSession(hm, furao.backends.get("numpy"), mesh, (48, 32))
    s0 = live.defaults(furao.SSAOParams(samples=4))
    live.result(s0, ("composite",))
    lit, _ = live.result(s0.apply({"light": [0.5, 0.0, -0.8]}), ("composite",))
    assert _ran(lit) == {"composite"}
    s2 = s0.apply({"yaw": 40.0, "zoom": 1.5})
    turned, _ = live.result(s2, ("composite",))
    assert _ran(turned) == {"surface", "ssao", "composite"}
    scene = Scene.of(mesh, width=48, height=32, fill=0.85 * 1.5,
                     direction=camera_direction(40.0, s0.pitch))
    fresh = furao.render(hm, scene.world_params(s2.ssao, hm.shape), s2.phong, "composite",
                         backend="numpy", view=scene.view("warp:cpu"))
    np.testing.assert_allclose(turned.composite, fresh.composite, rtol=0, atol=1e-6)


# -- saving -------------------------------------------------------------------------------------

def test_save_maps_and_the_preset_reproduce_the_render(tmp_path):
    config = _config(tmp_path / "view")
    live = config.new_session()
    # a light with a negative x (as the default's): its value starts with a minus sign
    s = config.initial.apply({"radius": 7.5, "ka": 0.8, "ks": 0.3, "light": [-0.2, -0.4, -0.9],
                              "sigma": 3.0, "specular": "kajiya-kay", "method": "horizon",
                              "slices": 3, "steps": 5})
    live.result(s, ("composite",))
    written = save_maps(live, s, config.source, config.outdir)
    assert sorted(p.name for p in written) == RENDER_FILES
    assert read_image(config.outdir / "height.png").dtype == np.uint16
    assert read_image(config.outdir / "composite.png").shape == (SIDE, SIDE, 3)
    # no temporary files left, only the bake record
    assert [p.name for p in config.outdir.glob(".*")] == [".fur.bake.json"]
    preset = save_preset(config.source, s, config.outdir)
    assert preset.name == PRESET_NAME
    saved = read_config(preset)
    assert (saved["slices"], saved["steps"], saved["method"]) == (3, 5, "horizon")
    assert saved["light"] == pytest.approx(list(s.phong.light_dir))
    assert main(["render", "--config", str(preset), "-o", str(tmp_path / "cli")]) == 0
    assert sorted(p.name for p in (tmp_path / "cli").iterdir() if p.name[0] != ".") == RENDER_FILES
    for name in RENDER_FILES:
        viewer = read_image(config.outdir / name).astype(int)
        cli = read_image(tmp_path / "cli" / name).astype(int)
        assert np.abs(viewer - cli).max() <= 1, name
    hm = furao.HeightMap.from_sample(SIDE, 0, blur_sigma=3.0, edge="wrap")
    fresh = furao.render(hm, s.ssao, s.phong, outputs="composite", backend="numpy")
    viewer = read_image(config.outdir / "composite.png").astype(int)
    assert np.abs(viewer - to_uint8(fresh, "composite").astype(int)).max() <= 1


def test_render_writes_the_files_save_maps_writes(tmp_path):
    assert main(["render", "--backend", "numpy", "--size", "24", "--steps", "2",
                 "-o", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir() if p.name[0] != ".") == RENDER_FILES


# -- the server ---------------------------------------------------------------------------------

def _header(frame: bytes) -> dict:
    """The JSON header of a binary frame message."""
    (length,) = struct.unpack(">I", frame[:4])
    return json.loads(frame[4:4 + length])


def _frames(ws, count: int, timeout: float = 60.0) -> list[dict]:
    """Read messages until ``count`` frames arrived; return their headers."""
    headers = []
    while len(headers) < count:
        message = ws.recv(timeout=timeout)
        if isinstance(message, bytes):
            headers.append(_header(message))
    return headers


def test_server_serves_only_its_page_and_refuses_other_origins(tmp_path):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with background(_config(tmp_path)) as url:
        assert b"furao view" in urllib.request.urlopen(url).read()
        assert urllib.request.urlopen(url + "static/viewer.js").status == 200
        for path in ("static/../session.py", "outputs/../pyproject.toml", "etc/passwd"):
            with pytest.raises(urllib.error.HTTPError) as err:
                urllib.request.urlopen(url + path)
            assert err.value.code == 404
        forged = urllib.request.Request(url, headers={"Host": "evil.example"})
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(forged)
        assert err.value.code == 400
        ws_url = url.replace("http", "ws") + "ws"
        with pytest.raises(InvalidStatus):
            with connect(ws_url, origin="http://evil.example"):
                pass
        with connect(ws_url, origin=url.rstrip("/")) as ws:
            init = json.loads(ws.recv(timeout=30))
            assert init["type"] == "init" and init["backend"] == "numpy"
    with background(_config(tmp_path, "--host", "127.0.0.1")) as url:  # --host: any origin
        with connect(url.replace("http", "ws") + "ws", origin="http://other.example") as ws:
            assert json.loads(ws.recv(timeout=30))["type"] == "init"


def test_latest_change_wins_and_errors_keep_the_server_running(tmp_path):
    from websockets.sync.client import connect

    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        _frames(ws, 1)
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"radius": -3}}))
        error = json.loads(ws.recv(timeout=30))
        assert error.pop("settings")["radius"] > 0  # unchanged, sent for the page to show
        assert error == {"type": "error", "id": 1, "controls": ["radius"],
                         "message": "SSAOParams.radius = -3 is out of range: "
                                    "must be > 0 and <= 1e+30"}
        ws.send(json.dumps({"type": "set", "id": 2, "params": {"samples": 96}}))
        for k in range(3, 13):
            ws.send(json.dumps({"type": "set", "id": k,
                                "params": {"light": [0.05 * k, -0.3, -0.9]}}))
        headers = _frames(ws, 1)
        while headers[-1]["id"] != 12:
            headers += _frames(ws, 1)
        assert len(headers) < 11  # changes made while a frame rendered were never rendered
        assert len(headers) + headers[-1]["dropped"] == 11
        ws.send("not json")
        assert json.loads(ws.recv(timeout=30))["type"] == "error"


def test_a_value_only_the_render_refuses_is_dropped_and_the_next_change_renders(tmp_path):
    # SSAOParams takes radius 1e20; render refuses the relief plus radius above 1e15
    from websockets.sync.client import connect

    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        first = _frames(ws, 1)[0]
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"radius": 1e20}}))
        error = json.loads(ws.recv(timeout=60))
        assert error["type"] == "error" and error["id"] == 1
        assert "lower height_scale or radius" in error["message"]
        # the error carries the settings in force: those of the frame that rendered
        assert error["settings"]["radius"] != 1e20
        assert error["settings"]["ka"] == Settings().phong.ka
        ws.send(json.dumps({"type": "set", "id": 2, "params": {"ka": 0.3}}))
        header = _frames(ws, 1)[0]
        assert header["id"] == 2  # a frame, not the radius's error again
        assert first["id"] == 0
        ws.send(json.dumps({"type": "save", "what": "preset"}))
        while not isinstance(message := ws.recv(timeout=60), str) or \
                json.loads(message)["type"] != "saved":
            pass
    saved = read_config(tmp_path / PRESET_NAME)
    assert saved["ka"] == 0.3 and saved["radius"] != 1e20  # what rendered, not what was refused


def _slow_first_render(monkeypatch, fail=None) -> list:
    """Patch LiveSession.render: record each frame's settings, sleep 1 s in the first (so
    that the changes sent meanwhile merge), and raise what ``fail(settings)`` gives, if any."""
    import threading
    import time

    renders, lock = [], threading.Lock()
    real_render = LiveSession.render

    def render(self, settings, *args, **kwargs):
        with lock:
            renders.append(settings)
            first = len(renders) == 1
        if first:
            time.sleep(1.0)
        if fail is not None and (exc := fail(settings)) is not None:
            raise exc
        return real_render(self, settings, *args, **kwargs)

    monkeypatch.setattr(LiveSession, "render", render)
    return renders


def _until_frame(ws, ident: int) -> list:
    """Every message up to and including the frame ``ident``."""
    messages = []
    while not messages or not isinstance(messages[-1], bytes) or \
            _header(messages[-1])["id"] != ident:
        messages.append(ws.recv(timeout=60))
    return messages


def test_a_refused_value_sent_with_another_control_leaves_that_one_applied(tmp_path):
    """A typed box and a slider moved in one task go as one message: the refused box is
    named, and the slider's value applies and renders."""
    from websockets.sync.client import connect

    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        _frames(ws, 1)
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"ka": 0.3, "radius": -3,
                                                               "sigma": -1}}))
        messages = _until_frame(ws, 1)
    errors = [json.loads(m) for m in messages if isinstance(m, str)]
    assert len(errors) == 1 and errors[0]["controls"] == ["radius", "sigma"]
    assert errors[0]["message"].startswith("SSAOParams.radius = -3 is out of range")
    assert errors[0]["settings"]["ka"] == 0.3 and errors[0]["settings"]["radius"] > 0
    assert errors[0]["settings"]["sigma"] == Settings().sigma


def test_a_relative_length_is_kept_in_the_textures_pixels(tmp_path):
    """"5%" (also as Python reads numbers: "1_0%") becomes pixels of the texture on arrival,
    so every later message can carry the settings."""
    from websockets.sync.client import connect

    assert Settings(texture=(40, 30)).apply({"radius": "5%"}).ssao.radius == 1.5
    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        _frames(ws, 1)
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"radius": "1_0%"}}))
        assert _frames(ws, 1)[0]["id"] == 1
        ws.send(json.dumps({"type": "set", "id": 2, "params": {"ka": -1}}))
        error = json.loads(ws.recv(timeout=30))
    assert error["controls"] == ["ka"] and error["settings"]["radius"] == 0.1 * SIDE


def test_a_preset_of_an_image_named_like_an_option(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Image.fromarray(np.full((16, 16, 3), 90, np.uint8)).save(tmp_path / "-fur.png")
    args = build_parser().parse_args(["view", "--backend", "numpy", "--no-browser", "-o",
                                      "out", "--", "-fur.png"])
    config = build_config(args)
    assert read_config(save_preset(config.source, config.initial, config.outdir))[
        "inputs"] == ["../-fur.png"]


def test_a_page_closed_during_a_save_leaves_whole_files_and_no_traceback(tmp_path, caplog):
    import gc
    import logging
    import time

    from websockets.sync.client import connect

    with caplog.at_level(logging.ERROR), background(_config(tmp_path / "o")) as url:
        with connect(url.replace("http", "ws") + "ws") as ws:
            assert json.loads(ws.recv(timeout=30))["type"] == "init"
            ws.send(json.dumps({"type": "save", "what": "maps"}))
        time.sleep(3)  # the save finishes after the page has gone
        gc.collect()
    assert sorted(p.name for p in (tmp_path / "o").iterdir() if p.name[0] != ".") == \
        RENDER_FILES
    assert not [r for r in caplog.records if "exception" in r.getMessage().lower()]


def test_outputs_are_404_until_the_first_save(tmp_path):
    with background(_config(tmp_path / "not-yet")) as url:
        with pytest.raises(urllib.error.HTTPError) as caught:
            urllib.request.urlopen(url + "outputs/composite.png")
    assert caught.value.code == 404


def test_page_controls_reach_a_large_photos_lengths_and_a_model_has_no_kajiya_kay():
    from furao.viewer.settings import page_controls

    initial = Settings(ssao=furao.SSAOParams().in_pixels(3000, 2000))
    controls = {c["name"]: c for g in page_controls(initial) for c in g["controls"]}
    for name in ("radius", "height_scale", "bias", "intensity"):
        value = initial.values()[name]
        assert controls[name]["max"] >= 2 * value, name
    assert controls["radius"]["max"] == 200 and controls["height_scale"]["max"] == 500
    assert controls["radius"]["relative"] and controls["height_scale"]["relative"]
    assert "kajiya-kay" in controls["specular"]["choices"]
    small = {c["name"]: c for g in page_controls(Settings(), model=True) for c in g["controls"]}
    assert small["radius"]["max"] == 64 and small["specular"]["choices"] == ["phong"]


def test_the_preset_of_a_project_folder_renders_that_folders_files(tmp_path, monkeypatch):
    """Started in a project folder with relative paths, the preset names them relative to
    itself: a copy of the folder renders its own photo into its own folder."""
    import shutil

    project = tmp_path / "shoot"
    project.mkdir()
    Image.fromarray(np.random.default_rng(1).integers(0, 256, (24, 24, 3), np.uint8)).save(
        project / "photo.png")
    monkeypatch.chdir(project)
    args = build_parser().parse_args(["view", "photo.png", "--backend", "numpy",
                                      "--no-browser", "-o", "out"])
    config = build_config(args)
    preset = save_preset(config.source, config.initial, config.outdir)
    saved = read_config(preset)
    assert saved["inputs"] == ["../photo.png"] and saved["outdir"] == "."
    shutil.copytree(project, tmp_path / "copy")
    monkeypatch.chdir(tmp_path)
    assert main(["render", "--config", str(tmp_path / "copy" / "out" / PRESET_NAME),
                 "--outputs", "composite"]) == 0
    assert (tmp_path / "copy" / "out" / "composite.png").exists()
    assert not (project / "out" / "composite.png").exists()


def test_a_model_frame_above_the_pixel_limit_is_refused(tmp_path, monkeypatch):
    from furao.resources import MAX_PIXELS_ENV

    monkeypatch.setenv(MAX_PIXELS_ENV, str(300_000))  # the built-in fur's 512² is below
    with pytest.raises(furao.FuraoError, match=r"the frame is 640×480 = 307,200 pixels, above"):
        _config(tmp_path, "--model", "sphere", "--size", "640x480")
    from furao.scene.view import Scene

    scene = Scene.builtin("sphere", width=640, height=480)
    hm = furao.HeightMap.from_sample(32)
    with pytest.raises(furao.FuraoError, match=r"the frame is 640×480"):
        furao.render(hm, furao.SSAOParams(radius=0.1, height_scale=0.01), backend="numpy",
                     view=scene.view(), outputs="composite")
    # furao view's own --max-pixels raises it (for this process, as furao render's does)
    _config(tmp_path, "--model", "sphere", "--size", "640x480", "--max-pixels", "400000")


def test_a_refused_change_merged_with_others_drops_only_itself(tmp_path, monkeypatch):
    """Two changes that arrive while a frame renders merge into one frame; the render refuses
    it (the radius). They render again one per frame: the radius's error names its id, and the
    light and ka sent with it render."""
    from websockets.sync.client import connect

    frames = _slow_first_render(monkeypatch)  # the changes below arrive during the first
    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"ka": 0.3}}))
        ws.send(json.dumps({"type": "set", "id": 2, "params": {"radius": 1e20}}))
        ws.send(json.dumps({"type": "set", "id": 3, "params": {"light": [0.2, -0.3, -0.9]}}))
        messages = _until_frame(ws, 3)
    renders = [(float(s.ssao.radius), s.phong.ka) for s in frames]
    errors = [json.loads(m) for m in messages if isinstance(m, str)]
    ids = [_header(m)["id"] for m in messages if isinstance(m, bytes)]
    assert [e["id"] for e in errors] == [2] and errors[0]["controls"] == ["radius"]
    assert "lower height_scale or radius" in errors[0]["message"]
    assert errors[0]["settings"]["ka"] == 0.3 and errors[0]["settings"]["radius"] != 1e20
    light = Settings().apply({"light": [0.2, -0.3, -0.9]}).values()["light"]
    assert errors[0]["settings"]["light"] == pytest.approx(light)
    assert ids == [0, 1, 3]  # the first frame, then ka alone, then the light (radius dropped)
    initial = renders[0][0]
    assert renders == [(initial, Settings().phong.ka), (1e20, 0.3), (initial, 0.3), (1e20, 0.3),
                       (initial, 0.3)]


def test_a_refused_value_in_a_drag_costs_a_frame_per_control_not_per_message(tmp_path,
                                                                            monkeypatch):
    """A refused radius merged with a 40-message light drag and a ka whose frame fails on
    the backend: each control renders once at its latest value (not each message), the
    radius and the failing ka are reported once each and dropped, the newest light renders,
    and the server does not loop on the failure."""
    import time

    from websockets.sync.client import connect

    # every change below arrives while the first frame renders; a normal radius with ka 0.3
    # fails on the backend (not a refused value)
    renders = _slow_first_render(monkeypatch, lambda s: RuntimeError("device lost") if (
        s.phong.ka == 0.3 and float(s.ssao.radius) < 1e6) else None)
    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        ws.send(json.dumps({"type": "set", "id": 1, "params": {"radius": 1e20}}))
        ws.send(json.dumps({"type": "set", "id": 2, "params": {"ka": 0.3}}))
        for k in range(3, 43):
            ws.send(json.dumps({"type": "set", "id": k,
                                "params": {"light": [0.01 * k, -0.3, -0.9]}}))
        messages = _until_frame(ws, 42)
        time.sleep(0.5)  # a looping server would go on rendering
    errors = [json.loads(m) for m in messages if isinstance(m, str)]
    assert [e["id"] for e in errors] == [1, 2]
    assert "lower height_scale or radius" in errors[0]["message"]
    assert errors[1]["message"] == "RuntimeError: device lost"
    assert errors[1]["settings"]["ka"] != 0.3 and errors[1]["settings"]["radius"] != 1e20
    # the first frame, the merged one, then radius, ka and light alone
    assert len(renders) == 5
    light = Settings().apply({"light": [0.42, -0.3, -0.9]}).phong.light_dir
    assert renders[-1].phong.light_dir == pytest.approx(light)


def test_frames_leave_in_render_order_when_encoders_finish_out_of_order(tmp_path, monkeypatch):
    """With three encoders and the second frame's JPEG slow, later frames finish first: they
    wait for it, so every rendered frame reaches the page, in order."""
    import threading
    import time

    from websockets.sync.client import connect

    from furao.viewer import server
    from furao.viewer.session import Frame

    monkeypatch.setattr(server, "ENCODERS", 3)
    renders, encodes, lock = [0], [0], threading.Lock()
    real_render, real_encode = LiveSession.render, Frame.encode

    def render(self, *args, **kwargs):
        with lock:
            renders[0] += 1
        return real_render(self, *args, **kwargs)

    def encode(self):
        with lock:
            encodes[0] += 1
            slow = encodes[0] == 2
        if slow:
            time.sleep(0.6)
        return real_encode(self)

    monkeypatch.setattr(LiveSession, "render", render)
    monkeypatch.setattr(Frame, "encode", encode)
    with background(_config(tmp_path)) as url, connect(url.replace("http", "ws") + "ws") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "init"
        headers = _frames(ws, 1)
        for k in range(1, 9):
            ws.send(json.dumps({"type": "set", "id": k,
                                "params": {"light": [0.05 * k, -0.3, -0.9]}}))
            time.sleep(0.1)
        while headers[-1]["id"] != 8:
            headers += _frames(ws, 1)
    ids = [h["id"] for h in headers]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert len(headers) == renders[0]  # no rendered frame was left unsent
    assert renders[0] >= 4  # the slow JPEG was overtaken by at least two renders


# -- the page in a real browser -----------------------------------------------------------------

@pytest.fixture(scope="module")
def browser():
    """Headless Debian Chromium through Playwright (no browser download)."""
    if not CHROMIUM.exists():
        pytest.skip(f"chromium is not installed at {CHROMIUM} (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, bypass_csp=True,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"])
        yield context
        context.close()


def _open(browser, url: str):
    tab = browser.new_page()
    tab.goto(url)
    tab.wait_for_function("window.furaoViewer && furaoViewer.framesDrawn > 0", timeout=60000)
    return tab


@pytest.fixture(scope="module")
def page(browser, tmp_path_factory):
    outdir = tmp_path_factory.mktemp("view")
    with background(_config(outdir)) as url:
        tab = _open(browser, url)
        tab.outdir = outdir
        yield tab
        tab.close()


def _pixels(tab) -> list[int]:
    return tab.evaluate("""() => { const c = document.getElementById('frame');
        return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data); }""")


def _next_frame(tab, action) -> dict:
    drawn = tab.evaluate("furaoViewer.framesDrawn")
    action()
    tab.wait_for_function(f"furaoViewer.framesDrawn > {drawn}", timeout=60000)
    return tab.evaluate("furaoViewer.lastFrame")


def test_page_loads_with_its_controls(page):
    assert page.evaluate("[document.getElementById('frame').width, "
                         "document.getElementById('frame').height]") == [SIDE, SIDE]
    assert "backend numpy" in page.inner_text("#source")
    assert page.locator("#controls input[type=range]").count() >= 10
    assert page.inner_text("#connection") == "live"


def test_moving_a_slider_changes_the_image(page):
    before = np.array(_pixels(page))
    header = _next_frame(page, lambda: page.locator("#c-radius").fill("30"))
    assert "ssao" in [s["name"] for s in header["stages"] if s["runs"]]
    after = np.array(_pixels(page))
    assert np.abs(after - before).max() > 10


def test_dragging_the_light_reruns_only_the_composite(page):
    box = page.locator("#light").bounding_box()
    assert box is not None

    def drag() -> None:
        page.mouse.move(box["x"] + 30, box["y"] + 40)
        page.mouse.down()
        page.mouse.move(box["x"] + 90, box["y"] + 70, steps=4)
        page.mouse.up()

    before = np.array(_pixels(page))
    _next_frame(page, drag)
    page.wait_for_function("furaoViewer.waiters.length === 0 && "
                           "furaoViewer.sentAt.size === 0", timeout=60000)
    assert page.get_attribute("#stages", "data-ran") == "composite,download"
    assert "composite" in page.inner_text("#stages tr.ran")
    assert np.abs(np.array(_pixels(page)) - before).max() > 10


def test_a_refused_value_shows_an_error_and_the_next_good_one_renders(page):
    box = page.locator("input[name=radius-value]")
    box.fill("0")
    box.press("Enter")
    page.wait_for_selector("#error:not([hidden])")
    assert "SSAOParams.radius = 0 is out of range" in page.inner_text("#error")
    assert "refused" in (box.get_attribute("class") or "")
    header = _next_frame(page, lambda: (box.fill("9"), box.press("Enter")))
    assert "R = 9" in next(s["reason"] for s in header["stages"] if s["name"] == "ssao")
    assert page.is_hidden("#error")
    # a value only the render refuses (the relief beyond float32): the page's settings go
    # back to the server's, the refused box keeps what was typed, outlined
    box.fill("1e20")
    box.press("Enter")
    page.wait_for_selector("#error:not([hidden])")
    assert "lower height_scale or radius" in page.inner_text("#error")
    assert page.evaluate("furaoViewer.settings.radius") == 9
    assert box.input_value() == "1e20" and "refused" in (box.get_attribute("class") or "")
    header = _next_frame(page, lambda: (box.fill("9.25"), box.press("Enter")))
    assert "R = 9.25" in next(s["reason"] for s in header["stages"] if s["name"] == "ssao")
    # the refused value, then another control at once (two messages): the error marks the
    # box whose message was refused, not the control touched last, and ka renders
    ka = page.locator("input[name=ka-value]")
    page.evaluate("""() => {
        const set = (name, value) => { const b = document.querySelector(`input[name=${name}]`);
            b.value = value; b.dispatchEvent(new Event('change')); };
        set('radius-value', '1e20');
        setTimeout(() => set('ka-value', '0.35'), 0); }""")
    page.wait_for_function("furaoViewer.lastError !== null && furaoViewer.sentAt.size === 0 "
                           "&& furaoViewer.lastFrame.id > furaoViewer.lastError.id",
                           timeout=60000)
    assert "lower height_scale or radius" in page.inner_text("#error")  # ka's frame kept it
    assert box.input_value() == "1e20" and "refused" in (box.get_attribute("class") or "")
    assert "refused" not in (ka.get_attribute("class") or "") and ka.input_value() == "0.35"
    assert page.evaluate("[furaoViewer.settings.radius, furaoViewer.settings.ka]") == [9.25, 0.35]
    _next_frame(page, lambda: (box.fill("9.5"), box.press("Enter")))  # a new radius clears it
    assert page.is_hidden("#error") and "refused" not in (box.get_attribute("class") or "")


def test_a_box_typed_then_a_slider_moved_at_once_marks_only_the_box(page):
    """A refused box and a slider moved in the same task go as one message: only the box is
    outlined, and the slider's later moves leave the error standing (the box still shows a
    value that is not in use) until the box gets a new value."""
    box, ka = page.locator("input[name=radius-value]"), page.locator("#c-ka")
    page.evaluate("""() => {
        const b = document.querySelector('input[name=radius-value]');
        b.value = '1e20'; b.dispatchEvent(new Event('change'));
        const k = document.getElementById('c-ka');
        k.value = '0.45'; k.dispatchEvent(new Event('input')); }""")
    page.wait_for_function("furaoViewer.lastError !== null && furaoViewer.sentAt.size === 0",
                           timeout=60000)
    assert "lower height_scale or radius" in page.inner_text("#error")
    assert "refused" in (box.get_attribute("class") or "")
    assert "refused" not in (ka.get_attribute("class") or "")
    assert page.evaluate("furaoViewer.settings.ka") == 0.45
    _next_frame(page, lambda: ka.fill("0.5"))
    assert page.is_visible("#error") and "refused" in (box.get_attribute("class") or "")
    _next_frame(page, lambda: (box.fill("9.5"), box.press("Enter")))
    assert page.is_hidden("#error") and "refused" not in (box.get_attribute("class") or "")


def test_a_length_box_takes_a_percentage_of_the_texture(page):
    box = page.locator("input[name=radius-value]")
    _next_frame(page, lambda: (box.fill("5%"), box.press("Enter")))
    assert page.evaluate("furaoViewer.settings.radius") == 0.05 * SIDE  # of its shorter side
    assert box.input_value() == "2" and page.input_value("#c-radius") == "2"
    _next_frame(page, lambda: (box.fill("9.5px"), box.press("Enter")))
    assert page.evaluate("furaoViewer.settings.radius") == 9.5


def test_a_reload_keeps_the_tabs_changes_and_reset_goes_back(browser, tmp_path):
    """A reload re-applies the controls the tab changed (not the others: a server restarted
    with other flags keeps those); Reset goes back to the starting settings; a new tab
    starts from them."""
    import socket

    with socket.socket() as probe:  # one port for both servers: the page's storage is its
        probe.bind(("127.0.0.1", 0))  # origin's
        port = probe.getsockname()[1]
    initial = Settings()
    with background(_config(tmp_path), port=port) as url:
        tab = _open(browser, url)
        _next_frame(tab, lambda: tab.evaluate("furaoViewer.change({ka: 0.9, sigma: 3})"))
        tab.wait_for_function("furaoViewer.sentAt.size === 0", timeout=60000)
        tab.reload()
        tab.wait_for_function("window.furaoViewer && furaoViewer.lastFrame !== null && "
                              "furaoViewer.lastFrame.id >= 1 && furaoViewer.sentAt.size === 0",
                              timeout=60000)
        assert tab.input_value("input[name=ka-value]") == "0.9"
        assert tab.evaluate("[furaoViewer.settings.ka, furaoViewer.settings.sigma]") == [0.9, 3]
        _next_frame(tab, lambda: tab.click("#reset"))
        assert tab.evaluate("[furaoViewer.settings.ka, furaoViewer.settings.sigma]") == \
            [initial.phong.ka, initial.sigma]
        _next_frame(tab, lambda: tab.evaluate("furaoViewer.change({ka: 0.9})"))
        tab.wait_for_function("furaoViewer.sentAt.size === 0", timeout=60000)
    with background(_config(tmp_path, "--sigma", "4"), port=port) as url:
        tab.reload()
        tab.wait_for_function("window.furaoViewer && furaoViewer.lastFrame !== null && "
                              "furaoViewer.lastFrame.id >= 1 && furaoViewer.sentAt.size === 0",
                              timeout=60000)
        assert tab.evaluate("[furaoViewer.settings.ka, furaoViewer.settings.sigma]") == [0.9, 4]
        tab.close()
        other = _open(browser, url)  # another tab starts from the viewer's own settings
        assert other.evaluate("furaoViewer.settings.ka") == initial.phong.ka
        other.close()


def test_save_writes_complete_files(page):
    assert "error" not in page.evaluate("(p) => furaoViewer.set(p)", {"radius": 9.5})
    page.click("#save-maps")
    page.wait_for_selector("#saved[data-what=maps]")
    files = page.get_attribute("#saved", "data-files").split(",")
    assert sorted(files) == RENDER_FILES
    for name in files:
        assert read_image(page.outdir / name).shape[:2][0] > 0
    link = page.get_attribute("#saved a", "href")
    assert link is not None and link.startswith("/outputs/")
    served = urllib.request.urlopen(page.url.rstrip("/") + link).read()
    assert served == (page.outdir / link.rsplit("/", 1)[1]).read_bytes()
    saved = read_image(page.outdir / "composite.png")
    as_sent = np.asarray(Image.open(io.BytesIO(encode_jpeg(saved)))).astype(int)
    shown = np.array(_pixels(page)).reshape(SIDE, SIDE, 4)[..., :3]
    assert np.abs(as_sent - shown).mean() < 1  # the page shows the JPEG of the saved frame
    page.click("#save-preset")
    page.wait_for_selector("#saved[data-what=preset]")
    preset = (page.outdir / PRESET_NAME).read_text()
    assert "radius = 9.5" in preset and "specular = " in preset


def test_switching_the_display_shows_other_maps(page):
    header = _next_frame(page, lambda: page.click("button[data-display=panel]"))
    assert header["display"] == "panel" and header["width"] > SIDE * 3
    header = _next_frame(page, lambda: page.click("button[data-display=composite]"))
    assert header["display"] == "composite"


def test_orbit_and_zoom_on_a_model_in_the_browser(browser, tmp_path):
    pytest.importorskip("warp")
    config = _config(tmp_path, "--model", "sphere", "--size", "64x48")
    with background(config) as url:
        tab = _open(browser, url)
        assert tab.evaluate("[furaoViewer.lastFrame.width, furaoViewer.lastFrame.height]") \
            == [64, 48]
        box = tab.locator("#frame").bounding_box()
        assert box is not None
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

        def orbit() -> None:
            tab.mouse.move(cx, cy)
            tab.mouse.down()
            tab.mouse.move(cx - 60, cy + 20, steps=3)
            tab.mouse.up()

        header = _next_frame(tab, orbit)
        tab.wait_for_function("furaoViewer.sentAt.size === 0", timeout=60000)
        settings = tab.evaluate("furaoViewer.settings")
        assert settings["yaw"] == pytest.approx(30.0, abs=0.5)
        assert "surface" in tab.get_attribute("#stages", "data-ran")
        header = _next_frame(tab, lambda: (tab.mouse.move(cx, cy), tab.mouse.wheel(0, -200)))
        assert tab.evaluate("furaoViewer.settings.zoom") > 1.0
        assert "surface" in [s["name"] for s in header["stages"] if s["runs"]]
        tab.close()


def test_settings_dataclass_replace_keeps_checks():
    with pytest.raises(ValueError, match="view.zoom"):
        replace(Settings(), zoom=10.0)

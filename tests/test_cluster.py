"""Baking a folder on a real Dask LocalCluster (worker processes on 127.0.0.1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from furao.batch import BakeSettings, find_images, run_batch
from furao.io import write_png
from furao.maps import parse_pack
from furao.params import SSAOParams

pytest.importorskip("distributed")


def test_local_cluster_bakes_a_folder_like_the_serial_run(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    folder = tmp_path / "library"
    folder.mkdir()
    for i in range(22):
        image = rng.integers(0, 256, (16 + i % 5, 18 + i % 3, 3), dtype=np.uint8)
        write_png(folder / f"fur{i:02d}.png", image)
    (folder / "fur99_corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    images = [str(p) for p in find_images([str(folder)])]
    settings = BakeSettings(ssao=SSAOParams(samples=4), backend="numpy",
                            maps=("height", "ao", "normal", "cavity", "composite"),
                            packs=(parse_pack("orm.png=R:ao,G:cavity,B:height"),))
    serial = run_batch(images, settings, tmp_path / "serial", progress=False)
    cluster = run_batch(images, settings, tmp_path / "cluster", cluster="local:2",
                        progress=False)
    assert len(serial.done) == len(cluster.done) == 22
    assert [o.source for o in cluster.failed] == [str(folder / "fur99_corrupt.png")]
    assert "cannot read image" in (cluster.failed[0].error or "")
    files = sorted((tmp_path / "serial").rglob("*.png"))
    assert len(files) == 22 * 6
    for path in files:
        twin = tmp_path / "cluster" / path.relative_to(tmp_path / "serial")
        assert path.read_bytes() == twin.read_bytes(), path.name
    assert not (tmp_path / "cluster" / "fur99_corrupt").exists()
    assert not list((tmp_path / "cluster").rglob("*.part"))

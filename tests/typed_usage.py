"""A user's script as docs/api.md writes it, checked with ``mypy --strict`` (``.ci/run``).

Never run, only type-checked: each ``assert_type`` pins what a call gives, and each
``type: ignore[...]`` marks a use the types must refuse (``--strict`` includes
``warn_unused_ignores``, so an ignore that is no longer needed fails the check).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from typing_extensions import assert_type

import furao
from furao import Length, SSAOParams, batch, maps

hm = furao.HeightMap.from_image("fur.jpg", blur_sigma=2.0)
paper = SSAOParams(samples=64, radius=12.0, method="hemisphere", height_scale=24.0)
relative = SSAOParams(radius="2.3%", height_scale=Length(9.375))
pixels = SSAOParams(radius="12px")
assert_type(relative.radius, "float | Length")
assert_type(relative.height_scale, "float | Length")

resolved = relative.in_pixels(*hm.shape[::-1])
radius_px: float = float(resolved.radius)  # float() of a Length raises, naming in_pixels
twice: float = relative.radius * 2  # type: ignore[operator]
unresolved: float = resolved.radius  # type: ignore[assignment]
SSAOParams(radius=b"12px")  # type: ignore[arg-type]
SSAOParams(samples="64")  # type: ignore[arg-type]

phong = furao.PhongComposite(ka=0.6, kd=0.6, ks=0.0, light_dir=(-0.35, -0.45, -0.82))
res = furao.render(hm, ssao=paper, phong=phong, outputs=("ao", "composite"), backend="numpy")
assert_type(res.timings, "dict[str, float]")
assert_type(res.total_seconds, float)
explained: str = res.plan.explain()
assert_type(res.composite, NDArray[np.floating[Any]])  # NumPy unless to_numpy=False
assert_type(res.outputs, dict[str, NDArray[np.floating[Any]]])
ao_mean: float = float(res.ao.mean())
on_device = furao.render(hm, paper, outputs="ao", backend="numpy", to_numpy=False)
assert_type(on_device.ao, Any)  # the backend's device array
positional = furao.render(hm, paper, phong, "ao", "numpy", None, None, False)
assert_type(positional, furao.RenderResult[Any])
misspelt = res.ambient  # type: ignore[attr-defined]
res.ao = res.ao  # type: ignore[assignment]  # read-only

params = SSAOParams.preset("quality", seed=1)
cavity = maps.cavity_map(res.outputs["height"], params.height_scale, scale=4.0, edge=hm.edge)
normal = maps.normal_map(res.outputs["normals"], y="directx")
assert_type(cavity, np.ndarray)
settings = batch.BakeSettings(ssao=params, maps=("ao", "normal"),
                              packs=(maps.parse_pack("orm.png=R:ao,G:cavity,B:height"),))
report = batch.run_batch(batch.find_images([Path("photos")]), settings, "library", jobs=2)
summary: str = report.summary()

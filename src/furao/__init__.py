"""furao: texture-driven ambient occlusion for realistic fur.

A fur photo becomes a height map (CIE L*), a de-shaded albedo, an SSAO ambient term and a
Phong-shaded image, on a flat texture or a 3D model, on NumPy, Warp or OpenCL.
"""

from __future__ import annotations

from . import backends, deshade, direction, samples
from .direction import Comb, DirectionOptions
from .heightmap import HeightMap
from .params import Camera, Length, PhongComposite, SSAOParams
from .pipeline import Plan, RenderResult, render
from .validation import FuraoError, InputRangeWarning

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "Comb",
    "DirectionOptions",
    "FuraoError",
    "HeightMap",
    "InputRangeWarning",
    "Length",
    "PhongComposite",
    "Plan",
    "RenderResult",
    "SSAOParams",
    "__version__",
    "backends",
    "deshade",
    "direction",
    "render",
    "samples",
]

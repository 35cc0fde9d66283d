"""furao: texture-driven ambient occlusion for realistic fur.

A fur photo becomes a height map (CIE L*), a de-shaded albedo, an SSAO ambient term and a
Phong-shaded image, on a flat texture or a 3D model, on NumPy, Warp or OpenCL.
"""

from __future__ import annotations

from . import backends
from .params import Camera, PhongComposite, SSAOParams
from .validation import FuraoError, InputRangeWarning

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "FuraoError",
    "InputRangeWarning",
    "PhongComposite",
    "SSAOParams",
    "__version__",
    "backends",
]

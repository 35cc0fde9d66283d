"""Test helper: OpenCL backends whose new float buffers start as NaN.

The OpenCL backend takes its buffers from a pool that hands a freed buffer back with its
old contents, so a kernel that leaves pixels unwritten could pass a test on an earlier
result's values; with every new output NaN first, it cannot.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def poison_new_buffers(impl: Any) -> Any:
    """Make ``impl`` (an OpenCL backend) fill each new float output with NaN; returns it."""
    if getattr(impl, "_poisoned", False) or not hasattr(impl, "_empty"):
        return impl
    real = impl._empty

    def empty(shape: tuple[int, ...], dtype: Any = None) -> Any:
        out = real(shape, dtype)
        if out.dtype.kind == "f" and out.size:
            out.fill(np.nan)
        return out

    impl._empty = empty
    impl._poisoned = True
    return impl

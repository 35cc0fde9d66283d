"""Recording and replaying a frame's Warp work (:class:`furao.replay.FrameCapture`)."""

from __future__ import annotations

from typing import Any

import warp as wp


class WarpFrameCapture:
    """Warp graph capture on one device: a CUDA graph on CUDA devices (Warp records and
    replays on CPU devices too, which the tests use)."""

    def __init__(self, device: Any) -> None:
        self.device = device

    def recording(self) -> Any:
        return wp.ScopedCapture(device=self.device)

    def replay(self, graph: Any) -> None:
        wp.capture_launch(graph)

    def busy(self) -> bool:
        return bool(self.device.is_capturing)

    def copy(self, dst: wp.array, src: wp.array) -> None:
        wp.copy(dst, src)

    def clone(self, src: wp.array) -> wp.array:
        return wp.clone(src, device=self.device)

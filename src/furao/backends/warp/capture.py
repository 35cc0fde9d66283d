"""Recording and replaying a frame's Warp work (:class:`furao.replay.FrameCapture`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import warp as wp

from .common import noting_cached


@dataclass(frozen=True)
class RecordedFrame:
    """A Warp graph and what its launches read or write without owning it (the cached
    device tables and scratch buffers, :func:`~furao.backends.warp.common.cached`): a CUDA
    graph holds only their addresses, so they live as long as the recording."""

    graph: Any
    kept: tuple[Any, ...]


class _Recording:
    graph: RecordedFrame | None = None


class WarpFrameCapture:
    """Warp graph capture on one device: a CUDA graph on CUDA devices (Warp records and
    replays on CPU devices too, which the tests use)."""

    def __init__(self, device: Any) -> None:
        self.device = device

    @contextmanager
    def recording(self) -> Iterator[_Recording]:
        recording = _Recording()
        with noting_cached() as kept, wp.ScopedCapture(device=self.device) as capture:
            yield recording
        recording.graph = RecordedFrame(capture.graph, tuple(kept))

    def replay(self, graph: RecordedFrame) -> None:
        wp.capture_launch(graph.graph)

    def busy(self) -> bool:
        return bool(self.device.is_capturing)

    def copy(self, dst: wp.array, src: wp.array) -> None:
        wp.copy(dst, src)

    def clone(self, src: wp.array) -> wp.array:
        return wp.clone(src, device=self.device)

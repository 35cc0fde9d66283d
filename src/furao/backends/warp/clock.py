"""The Warp CUDA device clocks: CUDA events recorded on the device's stream."""

from __future__ import annotations

from typing import Any

import warp as wp


class CudaClock:
    """A :class:`furao.backends.base.DeviceClock` of CUDA events on one Warp device."""

    clock = "cuda-events"

    def __init__(self, device: Any) -> None:
        self.device = device
        self.graph_device = device
        """The device whose work may be captured in a CUDA graph (device time)."""
        self._begin = wp.Event(device=device, enable_timing=True)
        self._end = wp.Event(device=device, enable_timing=True)

    def start(self) -> None:
        wp.get_stream(self.device).record_event(self._begin)

    def stop(self) -> float:
        wp.get_stream(self.device).record_event(self._end)
        return float(wp.get_event_elapsed_time(self._begin, self._end)) * 1e-3


class CudaMarks:
    """:class:`furao.backends.base.StageMarks` of CUDA events on one Warp device's stream."""

    clock = "cuda-events"

    def __init__(self, device: Any) -> None:
        self.device = device

    def mark(self) -> Any:
        event = wp.Event(device=self.device, enable_timing=True)
        wp.get_stream(self.device).record_event(event)
        return event

    def seconds(self, start: Any, stop: Any) -> float:
        return float(wp.get_event_elapsed_time(start, stop)) * 1e-3

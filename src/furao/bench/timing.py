"""Timing: warm-up, then the median of repeated runs, on the clock the backend offers.

Clocks, in order of preference:

1. the backend's own hook: an ``impl.time_events()`` method returning an :class:`EventTimer`
   (or None when the device has no event clock);
2. Warp CUDA devices (``impl.wp_device.is_cuda``): ``wp.Event(enable_timing=True)`` recorded on
   the device's stream, read with ``wp.get_event_elapsed_time``;
3. OpenCL queues created with profiling enabled (``impl.queue``): markers enqueued before and
   after the work, read from their profiling counters;
4. otherwise ``impl.synchronize()`` then ``time.perf_counter`` around the work ("host").

Every result says which clock it came from.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["EventTimer", "Timing", "device_timer", "measure"]


class EventTimer(Protocol):
    """A device clock: markers enqueued on the backend's queue around the timed work.

    A backend may offer one through an optional ``time_events() -> EventTimer | None`` method.
    """

    clock: str
    """Name of the clock, recorded with every result (e.g. "cuda-events")."""

    def start(self) -> None:
        """Enqueue the start marker (does not wait)."""
        ...

    def stop(self) -> float:
        """Enqueue the stop marker, wait for it, return seconds since the start marker."""
        ...


class _WarpCudaTimer:
    clock = "cuda-events"

    def __init__(self, device: Any) -> None:
        import warp as wp

        self._wp = wp
        self._device = device
        self._begin = wp.Event(device=device, enable_timing=True)
        self._end = wp.Event(device=device, enable_timing=True)

    def start(self) -> None:
        self._wp.get_stream(self._device).record_event(self._begin)

    def stop(self) -> float:
        self._wp.get_stream(self._device).record_event(self._end)
        return float(self._wp.get_event_elapsed_time(self._begin, self._end)) * 1e-3


class _OpenCLTimer:
    clock = "opencl-profiling"

    def __init__(self, queue: Any) -> None:
        import pyopencl as cl

        self._cl = cl
        self._queue = queue
        self._begin: Any = None

    def start(self) -> None:
        self._begin = self._cl.enqueue_marker(self._queue)

    def stop(self) -> float:
        end = self._cl.enqueue_marker(self._queue)
        end.wait()
        self._begin.wait()
        return (end.profile.end - self._begin.profile.end) * 1e-9


def device_timer(impl: object) -> EventTimer | None:
    """The device clock of a backend implementation object, or None (host clock)."""
    hook = getattr(impl, "time_events", None)
    if callable(hook):
        timer = hook()
        if timer is not None:
            return timer  # type: ignore[no-any-return]
    device = getattr(impl, "wp_device", None)
    if device is not None and getattr(device, "is_cuda", False):
        try:
            return _WarpCudaTimer(device)
        except Exception:  # noqa: BLE001 - fall back to the host clock
            return None
    queue = getattr(impl, "queue", None)
    if queue is not None:
        try:
            import pyopencl as cl

            if queue.properties & cl.command_queue_properties.PROFILING_ENABLE:
                return _OpenCLTimer(queue)
        except Exception:  # noqa: BLE001 - fall back to the host clock
            return None
    return None


def _noop() -> None:
    return None


@dataclass
class Timing:
    """Repeated timings of one piece of work, seconds."""

    samples_s: list[float]
    clock: str
    warmup: int
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def repeats(self) -> int:
        return len(self.samples_s)

    @property
    def median_s(self) -> float:
        return float(statistics.median(self.samples_s))

    @property
    def median_ms(self) -> float:
        return self.median_s * 1e3

    @property
    def spread(self) -> float:
        """(max − min) / median of the samples (0 for one sample)."""
        med = self.median_s
        return (max(self.samples_s) - min(self.samples_s)) / med if med > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "median_ms": self.median_ms,
            "min_ms": min(self.samples_s) * 1e3,
            "max_ms": max(self.samples_s) * 1e3,
            "repeats": self.repeats,
            "warmup": self.warmup,
            "clock": self.clock,
            "samples_ms": [s * 1e3 for s in self.samples_s],
            **({"note": self.note} if self.note else {}),
            **self.extra,
        }


def measure(fn: Callable[[], object], *, impl: object | None = None, repeats: int = 20,
            warmup: int = 3, setup: Callable[[], object] | None = None,
            use_events: bool = True, budget_s: float | None = None,
            min_repeats: int = 3) -> Timing:
    """Run ``fn`` ``warmup`` times, then time ``repeats`` runs; the device is synchronised.

    ``impl``: the backend implementation object (``Backend.impl``) whose device runs ``fn``;
    None for host-only work. ``setup`` runs (untimed) before each run. ``budget_s``: when
    the last warm-up run says ``repeats`` runs would take longer, fewer runs are timed (never
    fewer than ``min_repeats``), and the Timing's note says so.
    """
    sync = getattr(impl, "synchronize", _noop) if impl is not None else _noop
    timer = device_timer(impl) if (impl is not None and use_events) else None
    last = 0.0
    for _ in range(max(1, warmup)):
        if setup is not None:
            setup()
        sync()
        start = time.perf_counter()
        fn()
        sync()
        last = time.perf_counter() - start
    note = ""
    if budget_s is not None and last * repeats > budget_s:
        fewer = max(min_repeats, int(budget_s // max(last, 1e-9)))
        if fewer < repeats:
            note = (f"{fewer} runs instead of {repeats}: one run takes {last:.2f} s "
                    f"(budget {budget_s:g} s)")
            repeats = fewer
    samples: list[float] = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        sync()
        if timer is not None:
            try:
                timer.start()
                fn()
                samples.append(timer.stop())
                continue
            except Exception as exc:  # noqa: BLE001 - a broken event clock: use the host's
                note = (note + "; " if note else "") + \
                    f"device events failed ({type(exc).__name__}: {exc}); host clock used"
                timer = None
                samples.clear()
                sync()
        start = time.perf_counter()
        fn()
        sync()
        samples.append(time.perf_counter() - start)
    while len(samples) < repeats:  # runs lost to a failed event clock
        start = time.perf_counter()
        fn()
        sync()
        samples.append(time.perf_counter() - start)
    return Timing(samples_s=samples, clock=timer.clock if timer is not None else "host",
                  warmup=max(1, warmup), note=note)

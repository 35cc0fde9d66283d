"""Timing: warm-up, then the median of repeated runs, on the clock the backend offers.

Clocks: the backend's own, from the optional ``device_clock()`` method of the backend
Protocol (:class:`furao.backends.base.DeviceClock`: CUDA events on Warp CUDA devices, queue
markers on OpenCL queues with profiling on), else ``impl.synchronize()`` then
``time.perf_counter`` around the work ("host"). Nothing else of a backend is probed.

Every result says which clock it came from. These clocks time one call of the work between
two markers, so they include the host's launch gaps (Python, argument packing, allocations)
whenever the device waits for the host: the *call time*.

:func:`measure_stage` adds the *device time*, the device's execution of the work's kernels
alone:

- clocks with a ``graph_device`` (Warp on CUDA, "cuda-graph"): the work captured once in a
  CUDA graph (``graph_calls`` calls), replayed, each replay timed with CUDA events; a sample
  is one replay's time / ``graph_calls``;
- clocks offering ``record_events()`` (OpenCL, "opencl-kernel-events"): the events of the
  kernels each timed call enqueues, summed over (profile.end − profile.start); copies are not
  kernels and are not counted. Beside it, the OpenCL counterpart of a graph replay
  (``device_span_ms``, :func:`queue_span`): ``graph_calls`` calls enqueued back to back while
  a one-work-item kernel holds the queue, timed from that kernel's end to the last kernel's
  end, divided by the calls, so the launch gaps between the kernels count as they do in a
  graph and the host's do not;
- anything else ("none"): no device time (host-only backends have none of their own).
"""

from __future__ import annotations

import statistics
import time
import weakref
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext, suppress
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["DeviceTiming", "EventTimer", "Timing", "device_timer", "measure", "measure_stage",
           "queue_span"]

#: Calls of the work in one CUDA graph (device time on Warp CUDA devices).
GRAPH_CALLS = 10

#: The kernel that holds an OpenCL queue while :func:`queue_span` enqueues the timed calls.
_HOLD_SOURCE = """
__kernel void furao_hold(__global float *x, const int n) {
    float v = x[0];
    for (int i = 0; i < n; ++i) v = fma(v, 0.999999f, 1e-7f);
    x[0] = v;
}
"""


class EventTimer(Protocol):
    """A device clock: markers enqueued on the backend's queue around the timed work.

    A backend offers one through its optional ``device_clock() -> EventTimer | None`` method
    (the backend Protocol's :class:`~furao.backends.base.DeviceClock`).
    """

    clock: str
    """Name of the clock, recorded with every result (e.g. "cuda-events")."""

    def start(self) -> None:
        """Enqueue the start marker (does not wait)."""
        ...

    def stop(self) -> float:
        """Enqueue the stop marker, wait for it, return seconds since the start marker."""
        ...


def device_timer(impl: object) -> EventTimer | None:
    """The device clock ``impl.device_clock()`` offers, or None (host clock)."""
    hook = getattr(impl, "device_clock", None)
    if not callable(hook):
        return None
    try:
        return hook()
    except Exception:  # noqa: BLE001 - fall back to the host clock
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
    events: list[list[Any]] = field(default_factory=list, repr=False)
    """With ``measure(record_events=...)``: the events each timed run enqueued, per sample."""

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

    def spread_dict(self) -> dict[str, Any]:
        """min, max and every sample, ms (what a sweep's row keeps beside its median)."""
        return {"min_ms": min(self.samples_s) * 1e3, "max_ms": max(self.samples_s) * 1e3,
                "samples_ms": [s * 1e3 for s in self.samples_s]}

    def as_dict(self) -> dict[str, Any]:
        return {
            "median_ms": self.median_ms,
            **self.spread_dict(),
            "repeats": self.repeats,
            "warmup": self.warmup,
            "clock": self.clock,
            **({"note": self.note} if self.note else {}),
            **self.extra,
        }


def measure(fn: Callable[[], object], *, impl: object | None = None, repeats: int = 20,
            warmup: int = 3, setup: Callable[[], object] | None = None,
            use_events: bool = True, budget_s: float | None = None,
            min_repeats: int = 3,
            record_events: Callable[[], AbstractContextManager[list[Any]]] | None = None,
            ) -> Timing:
    """Run ``fn`` ``warmup`` times, then time ``repeats`` runs; the device is synchronised.

    ``impl``: the backend implementation object (``Backend.impl``) whose device runs ``fn``;
    None for host-only work. ``setup`` runs (untimed) before each run. ``budget_s``: when
    the last warm-up run says ``repeats`` runs would take longer, fewer runs are timed (never
    fewer than ``min_repeats``), and the Timing's note says so. ``record_events`` (e.g.
    ``OpenCLBackend.record_events``): entered around the timed runs; the events each timed
    run's ``fn`` adds to its list (read outside the timed span) go to ``Timing.events``.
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
    events: list[list[Any]] = []
    with record_events() if record_events is not None else nullcontext([]) as log:

        def host_run() -> None:
            """One run on the host clock, with the events it recorded."""
            first = len(log)
            start = time.perf_counter()
            fn()
            sync()
            samples.append(time.perf_counter() - start)
            events.append(log[first:])

        for _ in range(repeats):
            if setup is not None:
                setup()
            sync()
            if timer is not None:
                first = len(log)
                try:
                    timer.start()
                    fn()
                    samples.append(timer.stop())
                    events.append(log[first:])
                    continue
                except Exception as exc:  # noqa: BLE001 - a broken event clock: use the host's
                    note = (note + "; " if note else "") + \
                        f"device events failed ({type(exc).__name__}: {exc}); host clock used"
                    timer = None
                    samples.clear()
                    events.clear()
                    sync()
            host_run()
        while len(samples) < repeats:  # runs lost to a failed event clock
            if setup is not None:
                setup()
            sync()
            host_run()
    return Timing(samples_s=samples, clock=timer.clock if timer is not None else "host",
                  warmup=max(1, warmup), note=note,
                  events=events if record_events is not None else [])


@dataclass
class DeviceTiming:
    """Device time of one piece of work, seconds per call (no samples: none measured)."""

    samples_s: list[float]
    clock: str
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def median_ms(self) -> float | None:
        """Median device time, ms; None when there is none."""
        return float(statistics.median(self.samples_s)) * 1e3 if self.samples_s else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "device_ms": self.median_ms,
            "device_clock": self.clock,
            "device_samples_ms": [s * 1e3 for s in self.samples_s],
            **({"device_note": self.note} if self.note else {}),
            **self.extra,
        }


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _join(*parts: str) -> str:
    return "; ".join(p for p in parts if p)


def _kernel_seconds(events: list[Any]) -> float:
    """Summed (profile.end − profile.start) of completed OpenCL events, seconds."""
    total = 0
    for event in events:
        event.wait()
        total += event.profile.end - event.profile.start
    return total * 1e-9


def graph_times(fn: Callable[[], object], device: Any, replays: int,
                calls: int) -> DeviceTiming:
    """Capture ``calls`` calls of ``fn`` in one CUDA graph; time ``replays`` replays."""
    import warp as wp

    extra = {"device_graph_calls": calls}
    try:
        wp.synchronize_device(device)
        with wp.ScopedCapture(device=device) as capture:
            for _ in range(calls):
                fn()
        graph = capture.graph
        wp.capture_launch(graph)  # the first launch instantiates the graph: untimed
        wp.synchronize_device(device)
        stream = wp.get_stream(device)
        begin = wp.Event(device, enable_timing=True)
        end = wp.Event(device, enable_timing=True)
        samples: list[float] = []
        for _ in range(replays):
            stream.record_event(begin)
            wp.capture_launch(graph)
            stream.record_event(end)
            samples.append(float(wp.get_event_elapsed_time(begin, end)) * 1e-3 / calls)
    except Exception as exc:  # noqa: BLE001 - a stage that cannot be captured has no device time
        with suppress(Exception):  # the capture's own error is the one reported
            wp.synchronize_device(device)
        return DeviceTiming([], "cuda-graph", note=f"graph capture failed ({_one_line(exc)})",
                            extra=extra)
    return DeviceTiming(samples, "cuda-graph", extra=extra)


class _QueueHold:
    """A one-work-item kernel that keeps an OpenCL queue busy for a chosen time."""

    def __init__(self, impl: Any) -> None:
        import numpy as np
        import pyopencl as cl

        self._cl, self._np = cl, np
        self._queue = impl.queue
        self._kernel = cl.Kernel(cl.Program(impl.context, _HOLD_SOURCE).build(), "furao_hold")
        self._buffer = cl.Buffer(impl.context, cl.mem_flags.READ_WRITE, size=4)
        cl.enqueue_fill_buffer(self._queue, self._buffer, np.float32(1.0), 0, 4).wait()
        self._launch(1 << 10)[0].wait()  # first launch: untimed
        self._per_step_s = 1e-9
        self.measured(self._launch(1 << 14))

    def _launch(self, steps: int) -> tuple[Any, int]:
        """The kernel for ``steps`` steps: its event, and the steps."""
        return self._kernel(self._queue, (1,), (1,), self._buffer, self._np.int32(steps)), steps

    def hold(self, seconds: float) -> tuple[Any, int]:
        """Enqueue the kernel for about ``seconds`` and flush the queue."""
        held = self._launch(int(min(max(seconds / self._per_step_s, 1), 2**30)))
        self._queue.flush()
        return held

    def running(self, held: tuple[Any, int]) -> bool:
        """Whether a hold is still running (the work enqueued behind it waits)."""
        self._queue.flush()
        return bool(held[0].command_execution_status
                    != self._cl.command_execution_status.COMPLETE)

    def measured(self, held: tuple[Any, int]) -> float:
        """Wait for a hold and refine the time a step takes from it; its duration, s."""
        event, steps = held
        event.wait()
        seconds = (event.profile.end - event.profile.start) * 1e-9
        self._per_step_s = max(seconds / steps, 1e-12)
        return seconds


_holds: weakref.WeakKeyDictionary[Any, _QueueHold] = weakref.WeakKeyDictionary()

#: The longest a queue is held for one replay, s.
_LONGEST_HOLD_S = 4.0

#: Replays in a row not held, each with a longer hold, after which :func:`queue_span` stops.
_MISSES = 3


def queue_span(fn: Callable[[], object], *, impl: Any, calls: int, replays: int,
               call_s: float, setup: Callable[[], object] | None = None,
               budget_s: float | None = None) -> DeviceTiming:
    """Device time per call of ``calls`` back-to-back calls of ``fn`` on an OpenCL queue.

    Each replay enqueues a kernel that holds the queue (first for twice the host time of the
    calls, ``call_s`` a call, then for twice the enqueueing time the replays measure),
    enqueues the calls behind it, and times from the holding kernel's end to the last
    recorded kernel's end. Only replays whose calls were all enqueued while the queue was
    still held count; after one that was not, the next hold is twice as long (at most
    4 s), and after three in a row it stops (work that waits for the device, such as a new
    buffer on some drivers, is never held). ``device_span_held`` is the share of the replays
    run that counted; with none the timing has no samples and says why. ``budget_s`` caps
    the replays (never fewer than 3) and, for slow work, the calls a replay.
    """
    hold = _holds.get(impl)
    if hold is None:
        hold = _holds[impl] = _QueueHold(impl)
    call_s = max(call_s, 1e-6)
    if budget_s is not None:
        calls = max(1, min(calls, int(budget_s / (9.0 * call_s))))
        replays = max(3, min(replays, int(budget_s / (3.0 * calls * call_s))))
    hold_s = max(2.0 * calls * call_s, 2e-4)
    samples: list[float] = []
    held = missed = 0
    for replay in range(replays):
        if missed >= _MISSES:  # the work waits for the device: a longer hold cannot help
            replays = replay
            break
        impl.synchronize()
        busy = hold.hold(hold_s)
        start = time.perf_counter()
        with impl.record_events() as events:
            for _ in range(calls):
                if setup is not None:
                    setup()
                fn()
        enqueue_s = time.perf_counter() - start
        was_held = hold.running(busy)
        if not events:
            return DeviceTiming([], "opencl-queue-span", note="no kernels enqueued")
        events[-1].wait()
        hold.measured(busy)  # also refines the time a step takes
        if was_held:
            held += 1
            missed = 0
            samples.append((events[-1].profile.end - busy[0].profile.end) * 1e-9 / calls)
            hold_s = max(hold_s, 2.0 * enqueue_s)
        else:
            missed += 1
            hold_s = min(max(2.0 * hold_s, 2.0 * enqueue_s), _LONGEST_HOLD_S)
    note = "" if samples else (
        f"no span: the calls were never all enqueued within a hold of up to {hold_s:.3g} s "
        "(the work waits for the device, or enqueueing it takes longer)")
    return DeviceTiming(samples, "opencl-queue-span", note=note,
                        extra={"device_span_calls": calls,
                               "device_span_held": held / max(replays, 1)})


def measure_stage(fn: Callable[[], object], *, impl: object, repeats: int = 20,
                  warmup: int = 3, setup: Callable[[], object] | None = None,
                  budget_s: float | None = None, min_repeats: int = 3,
                  graph_calls: int = GRAPH_CALLS, graph_fn: Callable[[], object] | None = None,
                  graph_skip: str = "", device_note: str = "",
                  span_calls: int = GRAPH_CALLS) -> tuple[Timing, DeviceTiming]:
    """:func:`measure`'s call time of ``fn``, and its device time (see the module docstring).

    OpenCL: the kernel events are those of the very runs the call time times. Warp CUDA: after
    those runs, ``graph_fn`` (default ``fn``; it must not synchronise the device) captured in
    one graph of ``graph_calls`` calls (fewer where ``budget_s`` asks), the graph replayed as
    many times as the call time ran; ``setup`` runs on the host before each captured call;
    ``graph_skip`` (a reason) skips the capture. ``device_note`` is added to the device
    time's note. OpenCL queues also get :func:`queue_span` of ``graph_fn`` (default ``fn``)
    over ``span_calls`` calls (0: none) in the device time's ``device_span_ms``.
    """
    kw: dict[str, Any] = {"impl": impl, "repeats": repeats, "warmup": warmup, "setup": setup,
                          "budget_s": budget_s, "min_repeats": min_repeats}
    clock: Any = device_timer(impl)
    if clock is not None and callable(getattr(clock, "record_events", None)):
        t = measure(fn, record_events=clock.record_events, **kw)
        note = device_note
        if not all(t.events):
            return t, DeviceTiming([], "opencl-kernel-events",
                                   note=_join("no kernels enqueued", note))
        extra: dict[str, Any] = {"device_kernels": max(len(ev) for ev in t.events)}
        if span_calls > 0 and getattr(clock, "context", None) is not None:
            try:
                span = queue_span(fn if graph_fn is None else graph_fn, impl=clock,
                                  calls=span_calls, replays=t.repeats, call_s=t.median_s,
                                  setup=setup, budget_s=budget_s)
                extra.update({"device_span_ms": span.median_ms, **span.extra})
                note = _join(note, span.note)
            except Exception as exc:  # noqa: BLE001 - the kernel events still stand
                note = _join(note, f"no queue span ({_one_line(exc)})")
        return t, DeviceTiming([_kernel_seconds(ev) for ev in t.events],
                               "opencl-kernel-events", note=note, extra=extra)
    t = measure(fn, **kw)
    device = getattr(clock, "graph_device", None)
    if device is None:
        return t, DeviceTiming([], "none", note="no device clock on this backend (host only)")
    if graph_skip:
        return t, DeviceTiming([], "cuda-graph", note=graph_skip)
    calls = max(1, graph_calls)
    if budget_s is not None and t.median_s * calls * t.repeats > budget_s:
        calls = max(1, int(budget_s / max(t.median_s * t.repeats, 1e-9)))

    work = fn if graph_fn is None else graph_fn

    def call() -> None:
        if setup is not None:
            setup()
        work()

    d = graph_times(call, device, t.repeats, calls)
    d.note = _join(d.note, device_note)
    return t, d

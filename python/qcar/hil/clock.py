"""Clocks of a HIL session: lockstep (as fast as possible) and real-time pacing, and the timing
record of a node paced by the SYNCs it receives.

Both clocks are iterables of slot indices k (SYNC k is due at ``t0 + k*Ts``).

* :class:`LockstepClock` yields every slot at once: the run is deterministic and as fast as the
  nodes are.
* :class:`RealtimeClock` waits for each absolute deadline ``t0 + k*Ts`` in integer nanoseconds
  (never ``last + Ts``, so nothing accumulates): it sleeps until ``spin`` before the deadline and
  busy-waits the rest on the monotonic clock (a sleep overshoots by tens of µs, more under
  load). A tick whose work ran so long that the loop comes back more than ``max_late`` after the
  next slot's deadline is an *overrun*: every slot whose deadline passed more than ``max_late``
  ago is skipped, and the loop goes on with the first one after them -- at once if its deadline
  passed less than ``max_late`` ago, else at its deadline (ros2_control's controller manager
  skips to the next deadline ahead in the same way) -- never a burst of catch-up ticks. A wait
  that itself ends more than ``max_late`` late (the machine held the loop off) is an overrun
  too: no tick starts later than that after its deadline.
* :class:`SyncArrivals` records when a node that has no clock of its own (the plant process)
  handled each SYNC, against the slot grid the SYNC counter gives.

Lateness (start - deadline) of every tick goes into a preallocated array and nothing else is
computed in the loop; :func:`timing_stats` makes the summary's figures from it afterwards: p50,
p99, max, a histogram of fixed bins (:data:`HISTOGRAM_EDGES_US`, then "> 0.5 ms" and the skipped
slots) and the misses (ticks more than ``MISS_THRESHOLD`` late + skipped slots).
"""
from __future__ import annotations

import time

import numpy as np

__all__ = ["LockstepClock", "RealtimeClock", "SyncArrivals", "timing_stats", "histogram",
           "HISTOGRAM_EDGES_US", "HISTOGRAM_BINS", "MISS_THRESHOLD", "DEFAULT_SPIN"]

MISS_THRESHOLD = 0.5e-3        # [s] a tick that starts later than this after its deadline misses
DEFAULT_SPIN = 200e-6          # [s] busy wait before each deadline
HISTOGRAM_EDGES_US = (0, 10, 20, 50, 100, 200, 500)
# bin i holds lateness in (edge[i], edge[i+1]] µs (the first from 0 inclusive), then > 500 µs
HISTOGRAM_BINS = tuple(f"{a}-{b}us" for a, b in zip(HISTOGRAM_EDGES_US, HISTOGRAM_EDGES_US[1:])) \
    + (f">{HISTOGRAM_EDGES_US[-1]}us", "skipped")


def histogram(lateness_ns, skipped: int) -> dict:
    """Counts of ``lateness_ns`` per bin of HISTOGRAM_BINS, the skipped slots in the last."""
    late = np.asarray(lateness_ns, dtype=np.int64)
    edges_ns = np.asarray(HISTOGRAM_EDGES_US[1:], dtype=np.int64) * 1000
    counts = np.bincount(np.searchsorted(edges_ns, late, side="left"),
                         minlength=len(edges_ns) + 1)
    return dict(zip(HISTOGRAM_BINS, [int(c) for c in counts] + [int(skipped)]))


def timing_stats(lateness_ns, skipped: int, slots: int, miss_threshold: float = MISS_THRESHOLD,
                 **extra) -> dict:
    """The summary's timing figures of executed ticks' lateness and the skipped slots."""
    late_ns = np.asarray(lateness_ns, dtype=np.int64)
    late_ms = late_ns * 1e-6
    n_late = int(np.count_nonzero(late_ns > round(miss_threshold * 1e9)))
    executed = int(late_ns.size)

    def pct(q):
        return float(np.percentile(late_ms, q)) if executed else None

    misses = n_late + int(skipped)
    return {"mode": "realtime", "slots": int(slots), "executed": executed,
            "skipped": int(skipped), "late": n_late, "misses": misses,
            "miss_threshold_ms": miss_threshold * 1e3,
            "miss_fraction": misses / (executed + skipped) if executed + skipped else 0.0,
            "lateness_ms": {"p50": pct(50), "p99": pct(99),
                            "max": float(late_ms.max()) if executed else None},
            "lateness_histogram": histogram(late_ns, skipped), **extra}


class LockstepClock:
    """Every slot, no waiting."""

    realtime = False

    def __init__(self, n_slots: int):
        self.n_slots = int(n_slots)
        self.executed = 0

    def __iter__(self):
        for k in range(self.n_slots):
            self.executed = k + 1
            yield k

    def stats(self) -> dict:
        return {"mode": "lockstep", "slots": self.n_slots, "executed": self.executed}


class RealtimeClock:
    """Absolute-deadline pacing, sleep then spin, overruns skipped (see the module docstring).

    ``now_ns`` (integer nanoseconds, monotonic) and ``sleep`` (seconds) are injectable so the
    pacing can be tested on a simulated clock. Attributes read during the run (counters only):
    ``executed``, ``skipped``, ``overruns`` (events, each skipping one slot or more), ``late``
    (executed ticks later than ``miss_threshold``; none while ``max_late`` is at most it),
    ``last_lateness_ns``.
    """

    realtime = True

    def __init__(self, Ts: float, n_slots: int, spin: float = DEFAULT_SPIN,
                 max_late: float | None = None, miss_threshold: float = MISS_THRESHOLD,
                 now_ns=time.perf_counter_ns, sleep=time.sleep):
        if not Ts > 0:
            raise ValueError(f"sample time must be > 0 s, got {Ts}")
        if not 0.0 <= spin <= Ts:
            raise ValueError(f"spin must lie in [0, Ts = {Ts:g}] s, got {spin!r}")
        if max_late is None:              # MISS_THRESHOLD, but less than a period at short Ts
            max_late = min(MISS_THRESHOLD, Ts / 2)
        if not 0.0 <= max_late < Ts:
            raise ValueError(f"max_late must lie in [0, Ts = {Ts:g}) s, got {max_late!r}")
        self.Ts = float(Ts)
        self.n_slots = int(n_slots)
        self.spin, self.max_late, self.miss_threshold = float(spin), float(max_late), float(miss_threshold)
        self._now, self._sleep = now_ns, sleep
        self.lateness_ns = np.zeros(self.n_slots, dtype=np.int64)   # per executed tick
        self.work_ns = np.zeros(self.n_slots, dtype=np.int64)       # start -> back for the next
        self.executed = self.skipped = self.overruns = self.late = 0
        self.last_lateness_ns = 0
        self.t0_ns = None

    def deadline_ns(self, k: int) -> int:
        """Slot k's deadline: t0 + k*Ts rounded to the ns (exact for Ts a whole number of ns)."""
        return self.t0_ns + round(k * self._period)

    def __iter__(self):
        now, sleep, n = self._now, self._sleep, self.n_slots
        self._period = period = self.Ts * 1e9
        spin_ns, max_late_ns = round(self.spin * 1e9), round(self.max_late * 1e9)
        threshold_ns = round(self.miss_threshold * 1e9)
        lateness, work = self.lateness_ns, self.work_ns
        self.t0_ns = t0 = now() + round(period)         # one period of lead-in
        k, started = 0, None
        while k < n:
            deadline = t0 + round(k * period)
            t = now()
            if started is not None:
                work[self.executed - 1] = t - started
                started = None
            if t - deadline > max_late_ns:
                # Overrun: the slots whose deadlines passed more than max_late ago are gone; go on
                # with the first slot after them (run at once if its deadline just passed, else
                # waited for).
                oldest = t - max_late_ns
                ahead = max(int((oldest - t0) // period), k + 1)
                while t0 + round(ahead * period) < oldest:   # float floor at the boundary
                    ahead += 1
                self.overruns += 1
                self.skipped += min(ahead, n) - k
                k = ahead
                continue
            remaining = deadline - t
            if remaining > spin_ns:
                sleep((remaining - spin_ns) * 1e-9)
                t = now()
            while t < deadline:
                t = now()
            late = t - deadline
            if late > max_late_ns:
                continue        # the wait itself ended too late (a stall): an overrun, as above
            lateness[self.executed] = late
            self.last_lateness_ns = late
            self.executed += 1
            if late > threshold_ns:
                self.late += 1
            started = t
            yield k
            k += 1

    def stats(self) -> dict:
        """Timing statistics for the summary (lateness in ms, the histogram's bins in µs)."""
        work_ms = self.work_ns[:max(self.executed - 1, 0)] * 1e-6
        return timing_stats(
            self.lateness_ns[:self.executed], self.skipped, self.n_slots, self.miss_threshold,
            overruns=self.overruns, spin_us=self.spin * 1e6, max_late_ms=self.max_late * 1e3,
            work_ms={"p50": float(np.percentile(work_ms, 50)) if work_ms.size else None,
                     "p99": float(np.percentile(work_ms, 99)) if work_ms.size else None,
                     "max": float(work_ms.max()) if work_ms.size else None})


class SyncArrivals:
    """When a SYNC-paced node handled each SYNC, as lateness on the controller's slot grid.

    :meth:`record` takes each accepted SYNC's counter (1..``counter_max``, advancing by the slots
    the controller's clock went on, skipped ones included) and the time it was handled. The grid's
    origin is not known on this side: it is taken from the earliest arrival (the smallest
    ``arrival - slot*Ts``), so lateness here is the time beyond the fastest SYNC transport seen,
    and the skipped slots are the gaps in the counter. Arrays are preallocated for ``capacity``
    SYNCs; later ones are counted as ``unrecorded``.
    """

    def __init__(self, Ts: float, capacity: int, counter_max: int, now_ns=time.perf_counter_ns):
        self.Ts, self.counter_max = float(Ts), int(counter_max)
        self._now = now_ns
        self.arrival_ns = np.zeros(int(capacity), dtype=np.int64)
        self.slot = np.zeros(int(capacity), dtype=np.int64)
        self.count = self.unrecorded = 0
        self._last_counter = None
        self._slot = 0

    def record(self, counter: int, t_ns: int | None = None) -> None:
        t = self._now() if t_ns is None else t_ns
        if self._last_counter is not None:
            self._slot += (counter - self._last_counter) % self.counter_max
        self._last_counter = counter
        i = self.count
        if i >= self.arrival_ns.size:
            self.unrecorded += 1
            return
        self.arrival_ns[i], self.slot[i] = t, self._slot
        self.count = i + 1

    def lateness(self) -> tuple[np.ndarray, int]:
        """(lateness [ns] of every recorded SYNC, slots skipped between the first and the last)."""
        n = self.count
        if n == 0:
            return np.zeros(0, dtype=np.int64), 0
        slots = self.slot[:n]
        offsets = self.arrival_ns[:n] - np.round(slots * (self.Ts * 1e9)).astype(np.int64)
        skipped = int(slots[-1] - slots[0] + 1 - n)
        return offsets - offsets.min(), skipped

    def stats(self) -> dict:
        late, skipped = self.lateness()
        return timing_stats(late, skipped, int(late.size) + skipped, MISS_THRESHOLD,
                            reference="SYNC handled, against the slot grid through the "
                                      "earliest arrival", unrecorded=self.unrecorded)

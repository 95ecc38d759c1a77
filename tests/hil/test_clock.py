"""Clocks: absolute deadlines, skipped (not caught-up) overruns, the lateness statistics and
histogram, SYNC arrivals of a SYNC-paced node. The pacing runs on a simulated clock."""
import time

import numpy as np
import pytest

from qcar.hil.clock import HISTOGRAM_BINS, LockstepClock, RealtimeClock, SyncArrivals, histogram, timing_stats

MS = 1_000_000                     # ns


class SimClock:
    """A simulated monotonic clock in ns: every reading costs ``read_ns``, a sleep lasts what
    was asked plus ``overshoot(i)`` ns (i counts the sleeps)."""

    def __init__(self, read_ns=1, overshoot=lambda i: 0):
        self.t = 10**12
        self.read_ns, self.overshoot = read_ns, overshoot
        self.sleeps = 0

    def now(self):
        self.t += self.read_ns
        return self.t

    def sleep(self, s):
        assert s >= 0
        self.t += round(s * 1e9) + self.overshoot(self.sleeps)
        self.sleeps += 1


def clock_on(sim, Ts=1e-3, n=100, **kw):
    return RealtimeClock(Ts, n, now_ns=sim.now, sleep=sim.sleep, **kw)


def run(clock, sim, work_ns):
    """Iterate the clock; tick k's body takes work_ns(k) ns. Returns {slot: start time}."""
    starts = {}
    for k in clock:
        starts[k] = sim.t
        sim.t += work_ns(k)
    return starts


def test_deadlines_are_absolute_no_drift_over_ten_thousand_periods():
    rng = np.random.default_rng(3)
    work = rng.integers(0, int(0.85 * MS), 10_000)            # busy ticks, up to 85 % of Ts
    overshoot = rng.integers(0, 150_000, 20_000)              # sleeps wake up to 150 µs late
    sim = SimClock(read_ns=997, overshoot=lambda i: int(overshoot[i]))
    clock = clock_on(sim, n=10_000, spin=200e-6)
    starts = run(clock, sim, lambda k: int(work[k]))
    assert list(starts) == list(range(10_000))
    late = np.array([starts[k] - (clock.t0_ns + k * MS) for k in range(10_000)])
    # Every tick starts within one clock reading of t0 + k*Ts, the last as the first: a
    # relative wait (last + Ts) would have drifted by the sum of the overshoots (~0.75 s).
    assert late.min() >= 0 and late.max() < 997
    assert np.array_equal(clock.lateness_ns[:10_000], late)
    assert clock.skipped == clock.overruns == clock.late == 0
    assert clock.stats()["lateness_histogram"]["0-10us"] == 10_000


def test_deadlines_of_a_sample_time_off_the_ns_grid_do_not_accumulate_rounding():
    sim = SimClock()
    clock = clock_on(sim, Ts=1e-3 / 3, n=10_001)
    next(iter(clock))
    exact = clock.t0_ns + np.arange(10_001) * (1e6 / 3)
    got = np.array([clock.deadline_ns(k) for k in range(10_001)], dtype=float)
    assert np.max(np.abs(got - exact)) <= 0.5 + 1e-6          # rounded once, never summed


def test_overruns_are_counted_and_skipped_never_caught_up():
    sim = SimClock(read_ns=100)
    clock = clock_on(sim, n=200)
    slow = {10: 3.4 * MS, 20: 1.7 * MS, 50: 50.6 * MS}
    starts = run(clock, sim, lambda k: int(slow.get(k, 0.1 * MS)))
    executed = list(starts)
    # Tick 10 comes back 0.4 ms after slot 13's deadline: 11, 12 are gone, 13 runs 0.4 ms late
    # (within max_late 0.5 ms). Tick 20 comes back 0.7 ms after slot 21's: 21 is skipped and the
    # loop waits for 22. Tick 50 takes 50.6 periods: 51..100 are skipped, 101 is waited for.
    assert executed[:25] == list(range(11)) + list(range(13, 21)) + list(range(22, 28))
    assert 51 not in starts and executed[executed.index(50) + 1] == 101
    assert clock.overruns == 3 and clock.skipped == 2 + 1 + 50
    assert clock.executed == 200 - clock.skipped == len(executed)
    late = {k: starts[k] - (clock.t0_ns + k * MS) for k in executed}
    assert late[13] == pytest.approx(0.4 * MS, abs=1000)
    # No burst: after every overrun the next tick starts at its own deadline, one period apart.
    for k in (22, 101):
        assert 0 <= late[k] < 1000 and starts[k + 1] - starts[k] == pytest.approx(MS, abs=1000)
    assert clock.late == 0
    stats = clock.stats()
    assert stats["misses"] == stats["skipped"] == 53 and stats["overruns"] == 3
    assert stats["lateness_histogram"]["skipped"] == 53
    assert stats["lateness_histogram"]["200-500us"] == 1      # slot 13


def test_a_wake_up_later_than_max_late_skips_its_slot():
    # Sleeps 5 and 20 (the waits of slots 5 and 20) end 0.7 ms after their deadlines: those
    # slots are skipped and the next ones run on time; no tick starts more than 0.5 ms late.
    sim = SimClock(read_ns=100, overshoot=lambda i: int(0.9 * MS) if i in (5, 20) else 0)
    clock = clock_on(sim, n=50)
    starts = run(clock, sim, lambda k: int(0.1 * MS))
    assert list(starts) == [k for k in range(50) if k not in (5, 20)]
    assert clock.skipped == clock.overruns == 2 and clock.late == 0
    assert starts[6] - (clock.t0_ns + 6 * MS) < 1000
    stats = clock.stats()
    assert stats["misses"] == 2 and stats["lateness_histogram"]["skipped"] == 2
    assert stats["lateness_ms"]["max"] < 0.01


def test_ticks_late_beyond_the_miss_threshold_are_counted_as_late():
    # With max_late above the miss threshold a tick may run late enough to be a miss.
    sim = SimClock(read_ns=100, overshoot=lambda i: int(0.9 * MS) if i in (5, 20) else 0)
    clock = clock_on(sim, n=50, max_late=0.8e-3, miss_threshold=0.5e-3)
    starts = run(clock, sim, lambda k: int(0.1 * MS))
    assert list(starts) == list(range(50))
    assert clock.late == 2 and clock.skipped == 0
    stats = clock.stats()
    assert stats["misses"] == 2 and stats["lateness_histogram"][">500us"] == 2
    assert stats["lateness_ms"]["max"] == pytest.approx(0.7, abs=1e-3)   # 0.9 - the 0.2 ms spin


def test_an_overrun_at_the_end_does_not_run_past_the_last_slot():
    sim = SimClock()
    clock = clock_on(sim, n=10)
    starts = run(clock, sim, lambda k: 5 * MS if k == 8 else 0)
    assert list(starts) == list(range(9)) and clock.skipped == 1


def test_histogram_bins_by_hand():
    us = 1000
    late = [0, 10 * us, 10 * us + 1, 20 * us, 49 * us, 100 * us, 150 * us, 500 * us,
            500 * us + 1, 2 * MS]
    h = histogram(late, skipped=3)
    assert list(h) == list(HISTOGRAM_BINS)
    assert h == {"0-10us": 2, "10-20us": 2, "20-50us": 1, "50-100us": 1, "100-200us": 1,
                 "200-500us": 1, ">500us": 2, "skipped": 3}


def test_timing_stats_are_consistent():
    late = np.array([1000, 3000, 2000, 700_000, 5000])        # ns
    s = timing_stats(late, skipped=2, slots=10)
    assert s["executed"] == 5 and s["late"] == 1 and s["misses"] == 3
    assert s["miss_fraction"] == pytest.approx(3 / 7)
    # p99 interpolates between the 4th and 5th of 5 sorted values: 0.005 + 0.96 * (0.7 - 0.005)
    assert s["lateness_ms"] == {"p50": 0.003, "p99": pytest.approx(0.6722), "max": 0.7}
    assert sum(s["lateness_histogram"].values()) == s["executed"] + s["skipped"]
    assert s["lateness_histogram"][">500us"] == s["late"]
    empty = timing_stats(np.zeros(0, dtype=np.int64), 0, 0)
    assert empty["lateness_ms"] == {"p50": None, "p99": None, "max": None}
    assert empty["miss_fraction"] == 0.0


def test_sync_arrivals_against_the_counter_grid():
    Ts, us = 1e-3, 1000
    arrivals = SyncArrivals(Ts, 1000, counter_max=240)
    rng = np.random.default_rng(1)
    jitter = rng.integers(30 * us, 90 * us, 500)               # transport + wake-up
    jitter[77] = 20 * us                                       # the fastest arrival
    jitter[300] = 700 * us                                     # one late SYNC
    t_base, slot, expected = 5 * 10**12, 4, []
    for i in range(500):
        if i == 200:
            slot += 3                                          # the controller skipped 3 slots
        arrivals.record(slot % 240 + 1, t_base + slot * MS + int(jitter[i]))
        expected.append(int(jitter[i]) - 20 * us)
        slot += 1
    late, skipped = arrivals.lateness()
    assert skipped == 3 and np.array_equal(late, expected)     # wraps of the counter included
    s = arrivals.stats()
    assert s["executed"] == 500 and s["skipped"] == 3 and s["late"] == 1 and s["misses"] == 4
    assert s["slots"] == 503 and s["lateness_histogram"]["skipped"] == 3


def test_sync_arrivals_beyond_capacity_are_counted():
    arrivals = SyncArrivals(1e-3, 2, counter_max=240)
    for c in (1, 2, 3):
        arrivals.record(c, c * MS)
    assert arrivals.count == 2 and arrivals.stats()["unrecorded"] == 1


def test_real_clock_counts_an_injected_sleep_as_skipped_slots():
    # The injected sleep lasts at least 6 periods, so at least 5 slots must be skipped
    # whatever the machine's load (a lower bound only: no timing threshold).
    Ts = 1e-3
    clock = RealtimeClock(Ts, 100_000)
    executed, slept_at = [], None
    for k in clock:
        executed.append(k)
        if slept_at is not None:
            break                                                # the slot after the sleep
        if k >= 20:
            slept_at, skipped_before = k, clock.skipped
            time.sleep(6 * Ts)
    assert clock.skipped - skipped_before >= 5 and clock.overruns >= 1
    assert executed == sorted(set(executed))                     # each slot at most once
    assert executed[-1] >= slept_at + 6


@pytest.mark.parametrize("kw, match", [({"spin": 2e-3}, "spin"), ({"spin": -1e-6}, "spin"),
                                       ({"max_late": 1e-3}, "max_late")])
def test_bad_clock_parameters_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        RealtimeClock(1e-3, 10, **kw)


def test_lockstep_clock_yields_every_slot():
    clock = LockstepClock(5)
    assert list(clock) == [0, 1, 2, 3, 4] and clock.stats()["executed"] == 5

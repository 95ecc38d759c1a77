"""The process set-up of a real-time loop, as robotics runtimes make it (ros2_control's
controller manager, Orocos RTT): SCHED_FIFO, memory locked, no garbage collection in the loop.

:class:`RealtimeSetup` is a context manager around the loop. Each step is taken where the system
permits it and recorded either way (``as_dict()`` goes into summary.json, ``refusals()`` into the
run's last line), so a run on a machine without the privileges still runs, and says what it
lacked and the errno the kernel gave:

* SCHED_FIFO at ``priority`` (``sched_setscheduler``; CAP_SYS_NICE or an RLIMIT_RTPRIO >=
  ``priority``); other processes then cannot preempt the loop. The kernel's RT throttling
  (sched_rt_runtime_us) keeps 5 % of each second for everything else.
* ``mlockall(MCL_CURRENT | MCL_FUTURE)``: every page of the process resident now and later, so the
  loop takes no page fault (CAP_IPC_LOCK, or an RLIMIT_MEMLOCK above the process's size). Without
  the capability and with less than twice the process's size as the limit it is not tried:
  MCL_FUTURE would make later allocations fail once the limit is reached.
* timer slack 1 ns (``prctl(PR_SET_TIMERSLACK)``): the kernel may otherwise let a sleep of a
  normal-policy thread overshoot by 50 µs (a SCHED_FIFO thread has no slack anyway).
* the cyclic garbage collector: a full collection before the loop, the surviving heap frozen
  (``gc.freeze``: never scanned again), automatic collection off until the block ends, then a full
  collection there: the caller ends the block after the drive is off, the first point where a
  pause of tens of ms harms nothing. Lockstep runs skip the collection before (no deadline to
  protect, and it costs ~30 ms).

Everything is restored when the block ends (policy, memory lock, slack, gc).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource

__all__ = ["RealtimeSetup", "MCL_CURRENT", "MCL_FUTURE"]

MCL_CURRENT, MCL_FUTURE = 1, 2          # <sys/mman.h> on Linux
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
_CAP_IPC_LOCK = 14
_libc = None


def _c_library():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    return _libc


def _errno_text(code: int) -> str:
    return f"{errno.errorcode.get(code, str(code))} ({os.strerror(code)})"


def mlockall(flags: int) -> int:
    """``mlockall(flags)``; 0 or the errno (ENOSYS where libc has no such call)."""
    libc = _c_library()
    if not hasattr(libc, "mlockall"):
        return errno.ENOSYS
    return 0 if libc.mlockall(ctypes.c_int(flags)) == 0 else ctypes.get_errno()


def munlockall() -> None:
    libc = _c_library()
    if hasattr(libc, "munlockall"):
        libc.munlockall()


def timer_slack(ns: int | None = None) -> int | None:
    """The calling thread's timer slack [ns]; with ``ns``, set it first. None where unsupported."""
    libc = _c_library()
    if not hasattr(libc, "prctl"):
        return None
    if ns is not None and libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
        return None
    slack = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    return slack if slack >= 0 else None


def _has_ipc_lock() -> bool:
    try:
        with open("/proc/self/status") as f:
            caps = next(line for line in f if line.startswith("CapEff:"))
    except (OSError, StopIteration):
        return False
    return bool(int(caps.split()[1], 16) >> _CAP_IPC_LOCK & 1)


def _mapped_bytes() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def memlock_room() -> str | None:
    """Why mlockall(MCL_FUTURE) is not tried (None: it may be). Without CAP_IPC_LOCK the lock
    counts against RLIMIT_MEMLOCK; a limit below the process's size fails at once (the kernel
    says ENOMEM, and is asked), one above it but below twice it would fail later allocations."""
    soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    if soft == resource.RLIM_INFINITY or _has_ipc_lock():
        return None
    mapped = _mapped_bytes()
    if soft < mapped or soft >= 2 * mapped:
        return None
    return (f"not tried: RLIMIT_MEMLOCK {soft >> 20} MiB, the process maps {mapped >> 20} MiB; "
            "locking its future pages could make later allocations fail")


class RealtimeSetup:
    """See the module docstring. ``priority`` 0: no SCHED_FIFO; ``lock_memory`` False: no
    mlockall; ``collect`` False: no collection before the loop (lockstep)."""

    def __init__(self, priority: int = 0, lock_memory: bool = False, collect: bool = True):
        self.priority, self.lock_memory, self.collect = int(priority), bool(lock_memory), collect
        self.fifo = {"requested": self.priority, "applied": False, "error": None}
        self.memory = {"requested": self.lock_memory, "applied": False, "error": None}
        self.gc = {"frozen_objects": 0, "collected_before": False,
                   "young_objects_at_end": None}
        self.slack_ns = None
        self._old_sched = self._old_slack = None
        self._gc_was_enabled = True

    # ------------------------------------------------------------------ steps

    def _enter_fifo(self) -> None:
        if self.priority <= 0:
            return
        if not hasattr(os, "sched_setscheduler"):
            self.fifo["error"] = "not available on this system"
            return
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except OSError as exc:
            self.fifo["error"] = "refused: " + _errno_text(exc.errno or 0)
            return
        self._old_sched = old
        self.fifo["applied"] = True

    def _enter_memory(self) -> None:
        if not self.lock_memory:
            return
        why_not = memlock_room()
        if why_not is not None:
            self.memory["error"] = why_not
            return
        code = mlockall(MCL_CURRENT | MCL_FUTURE)
        if code:
            self.memory["error"] = "refused: " + _errno_text(code)
        else:
            self.memory["applied"] = True

    def _enter_gc(self) -> None:
        self._gc_was_enabled = gc.isenabled()
        if self.collect:
            gc.collect()
            self.gc["collected_before"] = True
        gc.freeze()             # long-lived objects out of the collector's way for the whole run
        self.gc["frozen_objects"] = gc.get_freeze_count()
        gc.disable()

    def __enter__(self) -> "RealtimeSetup":
        self._enter_gc()        # first: mlockall then also locks what the collection left
        self._enter_memory()
        if self.priority > 0:
            self._old_slack = timer_slack()
            self.slack_ns = timer_slack(1)
        self._enter_fifo()
        return self

    def __exit__(self, *exc) -> None:
        if self._old_sched is not None:
            os.sched_setscheduler(0, *self._old_sched)
        if self._old_slack is not None:
            timer_slack(self._old_slack)
        if self.memory["applied"]:
            munlockall()
        # objects allocated and not freed since the collection before the loop (gc-tracked)
        self.gc["young_objects_at_end"] = gc.get_count()[0]
        gc.unfreeze()
        if self._gc_was_enabled:
            gc.enable()
        if self.collect:
            gc.collect()

    # ------------------------------------------------------------------ reporting

    @property
    def scheduling(self) -> str:
        """One line: the policy the loop ran under (and why not SCHED_FIFO where refused)."""
        if self.fifo["applied"]:
            return f"SCHED_FIFO {self.priority}"
        if self.priority <= 0:
            return "default (no real-time priority requested)"
        return f"default (SCHED_FIFO {self.priority} {self.fifo['error']})"

    def refusals(self) -> list[str]:
        """What was asked for and not granted, for the run's last line."""
        out = []
        if self.priority > 0 and not self.fifo["applied"]:
            out.append(f"SCHED_FIFO {self.priority} {self.fifo['error']}")
        if self.lock_memory and not self.memory["applied"]:
            out.append(f"mlockall {self.memory['error']}")
        return out

    def as_dict(self) -> dict:
        return {"sched_fifo": dict(self.fifo), "mlockall": dict(self.memory),
                "refused": self.refusals(),
                "timer_slack_ns": self.slack_ns,
                "gc": {**self.gc, "in_loop": "disabled (heap frozen)",
                       "collected_after": bool(self.collect)}}

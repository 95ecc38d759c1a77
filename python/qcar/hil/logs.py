"""Run logs: bus traffic, signals, summary.

* :class:`BusLog` writes every frame the logging node (the controller) sends or receives, which
  is every frame on the bus: ``bus.log`` in candump -L format, stamped in epoch seconds as
  can-utils stamps (qcar.io.candump; python-can's CanutilsLogWriter, with a short path for plain
  frames: :class:`CandumpWriter`; read by ``cantools decode``, python-can's LogReader and
  can-utils' ``log2asc`` and ``canplayer``), optionally ``bus.asc`` / ``bus.blf`` (python-can's writers).
* :class:`SignalTable` writes one CSV of numeric columns, a formatted line per row (an even cost
  per tick, no stalls).
* :func:`write_summary` writes summary.json atomically (temp file, fsync, rename): a reader never
  sees half a summary.
* :class:`LogDir` owns the run's directory: it must be new or empty (no stale files of an earlier
  run), it is locked for the run (``run.lock``, created exclusively: a second run into it is
  refused), and every file in it is created exclusively without following symlinks.

Everything is closed (flushed) by :meth:`close`, which the session calls in a ``finally`` so a
fault or Ctrl-C still leaves complete files. A write that fails (disk full, I/O error) raises
:class:`LogWriteError` once, so that the session stops the drive; the text logs are written with
``os.write`` (:class:`BlockFile`), so what reached the disk is known to the byte: what did not,
and the frames of the stop sequence after it, are kept in memory (bounded) and written at close.
For that close and the final summary the directory holds a reserve of disk space
(:data:`RESERVE`, written when the run starts), released just before they need it: a disk that
fills up during the run still gets the stop sequence and a summary that says ``"error"``.
"""
from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path

import can
import numpy as np

from qcar.io.candump import LOCKSTEP_EPOCH

__all__ = ["BusLog", "BlockFile", "CandumpWriter", "SignalTable", "write_summary", "BUS_LOG_FORMATS",
           "LogDir", "LogDirError", "LogWriteError", "RESERVE", "INTERNAL_FILES"]

BUS_LOG_FORMATS = ("log", "asc", "blf")
_LOG_CHANNEL = "can0"       # channel name written to the candump log


LOCK_NAME = "run.lock"
# [bytes] disk space held from the start of a run for its end: the text logs' last lines (the
# stop sequence: at most a few thousand cycles of four frames) and the final summary.
RESERVE = {"logs": 2 << 20, "summary": 256 << 10}
RESERVE_PIECE = 256 << 10   # [bytes] per reserve file (a per-file size limit still lets it be made)


def _reserve_names(kind: str) -> list[str]:
    return [f".reserve-{kind}-{i}" for i in range(-(-RESERVE[kind] // RESERVE_PIECE))]


INTERNAL_FILES = frozenset({LOCK_NAME, *(n for kind in RESERVE for n in _reserve_names(kind))})
BLOCK = 1 << 16             # [bytes] a text log is written in blocks of this size
PENDING_MAX = 8 << 20       # [bytes] kept in memory after a failed write, for the retry at close
_os_write = os.write        # every log byte goes through here (tests put a full disk in its place)
_EXCLUSIVE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)


class LogDirError(ValueError):
    """The log directory cannot be used for a new run (nothing was written)."""


class LogWriteError(OSError):
    """A log file could not be written (disk full, I/O error)."""


def check_log_dir(path) -> Path:
    """``path`` if a new run may use it: absent (it will be created) or an empty directory."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise LogDirError(f"--log-dir {str(path)!r} exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        raise LogDirError(f"--log-dir {str(path)!r} is not empty (files of an earlier run?): "
                          "give a new or empty directory")
    return path


class LogDir:
    """The run's directory, created or checked empty, and locked (see the module docstring)."""

    def __init__(self, path):
        self.path = check_log_dir(path)
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.path / LOCK_NAME, _EXCLUSIVE, 0o644)
        except FileExistsError:
            raise LogDirError(f"--log-dir {str(self.path)!r} is in use by another run "
                              f"({LOCK_NAME} exists)") from None
        os.write(fd, f"{os.getpid()}\n".encode())
        os.close(fd)
        if any(p.name != LOCK_NAME for p in self.path.iterdir()):   # raced with another run
            raise LogDirError(f"--log-dir {str(self.path)!r} was written by another run")
        self._reserve()

    def _reserve(self) -> None:
        """Write the reserve files (random bytes: a compressing file system must store them)."""
        try:
            for path in (p for kind in RESERVE for p in self.reserve_paths(kind)):
                fd = os.open(path, _EXCLUSIVE, 0o600)
                try:
                    _write_all(fd, os.urandom(RESERVE_PIECE))
                    os.fsync(fd)
                finally:
                    os.close(fd)
        except OSError as exc:
            self.unlock()
            need = sum(RESERVE.values())
            raise LogDirError(f"--log-dir {str(self.path)!r}: cannot reserve {need} bytes for the "
                              f"end of the run ({exc.strerror or exc}); free some space") from None

    def reserve_paths(self, kind: str) -> list[Path]:
        return [self.path / name for name in _reserve_names(kind)]

    def release(self, kind: str) -> None:
        """Give the reserve ``kind`` ("logs", "summary") back to the file system."""
        for path in self.reserve_paths(kind):
            path.unlink(missing_ok=True)

    def create(self, name: str, binary: bool = False, buffering: int = -1):
        """A new file in the directory, opened for writing (never an existing one or a link)."""
        fd = os.open(self.path / name, _EXCLUSIVE, 0o644)
        if buffering == BLOCK and not binary:
            return BlockFile(fd, name)
        if binary:
            return os.fdopen(fd, "wb", buffering=buffering)
        return os.fdopen(fd, "w", newline="", buffering=buffering)

    def unlock(self) -> None:
        for kind in RESERVE:
            self.release(kind)
        (self.path / LOCK_NAME).unlink(missing_ok=True)


def _write_all(fd: int, data) -> None:
    view = memoryview(data)
    while view:
        view = view[_os_write(fd, view):]


class BlockFile:
    """A text file written with ``os.write`` in blocks of BLOCK bytes.

    It knows exactly what reached the file: a write that fails (disk full) leaves the file a
    prefix of the text and raises; the rest, and what is written after (the stop sequence), is
    kept in memory up to PENDING_MAX (beyond that everything later is dropped, so the file stays
    a prefix) and written by :meth:`close`. ``read`` exists for python-can's writers, which take
    an object with ``read`` and ``write`` as an open file.
    """

    def __init__(self, fd: int, name: str):
        self._fd, self.name = fd, name
        self._buf = bytearray()
        self._lines: list[str] = []   # written, not yet in _buf
        self._chars = 0
        self.failed: OSError | None = None
        self.dropped = 0              # writes dropped after PENDING_MAX (lines of a text log)
        self.closed = False

    def write(self, text: str) -> int:
        if self.failed is not None:   # nothing more reaches the disk before close
            data = text.encode()
            if self.dropped or len(self._buf) + len(data) > PENDING_MAX:
                self.dropped += 1
            else:
                self._buf += data
            return len(text)
        # Lines are kept as strings and encoded a block at a time (one encode and one copy per
        # block instead of per line).
        self._lines.append(text)
        self._chars += len(text)
        if self._chars >= BLOCK:
            self.flush()
        return len(text)

    def _take_lines(self) -> None:
        if self._lines:
            self._buf += "".join(self._lines).encode()
            self._lines.clear()
            self._chars = 0

    def flush(self) -> None:
        self._take_lines()
        if self.failed is not None or self.closed:
            return
        try:
            while self._buf:
                del self._buf[:_os_write(self._fd, self._buf)]
        except OSError as exc:
            self.failed = exc
            raise

    def read(self, *_):
        raise OSError(errno.EBADF, f"{self.name} is open for writing")

    @property
    def complete(self) -> bool:
        """Every byte given to :meth:`write` is in the file."""
        return self.closed and not self._buf and not self._lines and not self.dropped

    def close(self) -> None:
        """Write what is pending (once more after a failure) and close; raises if that fails."""
        if self.closed:
            return
        self.failed = None
        try:
            self.flush()
        finally:
            os.close(self._fd)
            self.closed = True


def _failed(writer, exc: Exception) -> None:
    """A writer's write failed: LogWriteError the first time (unless ``quiet``: the stop
    sequence), only recorded after that."""
    if writer.failed is not None:
        return
    writer.failed = f"{writer.name}: {exc}"
    if not writer.quiet:
        raise LogWriteError(errno.EIO, writer.failed) from exc


def _guarded(method):
    """A writer method that raises LogWriteError on its first failure; after it the method still
    runs (its BlockFile keeps what it writes for the retry at close) and errors are only
    recorded. With the writer's ``quiet`` set (the stop sequence) nothing raises."""
    def guarded(self, *args):
        try:
            return method(self, *args)
        except (OSError, ValueError) as exc:        # ValueError: I/O on a closed file
            _failed(self, exc)
            return None
    return guarded


def trim_partial_line(path) -> None:
    """Cut a text log after its last complete line (a write that failed may leave half a line)."""
    with open(path, "rb+") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - 4096))
        tail = f.read()
        keep = size - len(tail) + tail.rfind(b"\n") + 1 if b"\n" in tail else 0
        if keep < size:
            f.truncate(keep)


class CandumpWriter(can.CanutilsLogWriter):
    """python-can's candump -L writer with a short path for plain data frames.

    python-can's ``on_message_received`` runs ~10 branches per frame (error, extended, remote,
    FD, channel naming); a lockstep tick logs four frames. For a classic data frame with an
    11-bit ID and no channel of its own (every frame the HIL nodes send) this writes the very
    line python-can would, with one format; anything else goes to python-can's method
    (tests/hil/test_bus_and_logs.py compares both line for line).
    """

    def on_message_received(self, msg: can.Message) -> None:
        first = self.last_timestamp
        if (first is None or msg.channel is not None or msg.is_extended_id or msg.is_error_frame
                or msg.is_remote_frame or msg.is_fd):
            super().on_message_received(msg)
            return
        timestamp = msg.timestamp
        if timestamp is None or timestamp < first:
            timestamp = first            # python-can's rule: never before the first frame
        self.file.write(f"({timestamp:f}) {self.channel} {msg.arbitration_id:03X}#"
                        f"{msg.data.hex().upper()}{' R' if msg.is_rx else ' T'}\n")


class BusLog:
    """Writers for the frames on the bus (candump .log always, .asc/.blf on request).

    Timestamps are epoch seconds, as can-utils writes them (qcar.io.candump): ``plant_time``
    (lockstep) stamps every frame with the fixed LOCKSTEP_EPOCH plus the bus's plant time, set by
    :meth:`cycle` at each SYNC (slot k: k·Ts) plus 1 µs per frame of the cycle, so the log is
    monotonic in one frame order, plays back at plant speed and is the same bytes for the same
    seed; otherwise (real time) with the real clock when the frame is logged.
    """

    name = "bus.log"

    def __init__(self, log_dir, formats: tuple[str, ...] = ("log",), plant_time: bool = False):
        unknown = [f for f in formats if f not in BUS_LOG_FORMATS]
        if unknown:
            raise ValueError(f"--bus-log format(s) {unknown} unknown; allowed: "
                             f"{', '.join(BUS_LOG_FORMATS)}")
        if not isinstance(log_dir, LogDir):
            log_dir = LogDir(log_dir)
        self.frames = 0
        self.failed: str | None = None
        self.quiet = False
        self.plant_time = bool(plant_time)
        self._t, self._n, self._last = 0.0, 0, 0.0
        self._text = log_dir.create("bus.log", buffering=BLOCK)
        self._candump = CandumpWriter(self._text, channel=_LOG_CHANNEL)
        self._text_write = self._text.write
        self._heads: dict[int, str] = {}
        self._writers = [self._candump]
        if "asc" in formats:
            self._writers.append(can.ASCWriter(log_dir.create("bus.asc")))
        if "blf" in formats:
            self._writers.append(can.BLFWriter(log_dir.create("bus.blf", binary=True)))
        self.paths = [log_dir.path / f"bus.{f}" for f in ("log", "asc", "blf")
                      if f == "log" or f in formats]
        self._dead: list = []           # writers that failed (closed at the end)

    def cycle(self, t: float) -> None:
        """A SYNC at plant time ``t`` [s] (lockstep stamps)."""
        self._t, self._n = t, 0

    def write(self, msg: can.Message) -> None:
        """Log one frame (received, or sent by the logging node: then ``is_rx`` is False)."""
        msg.channel = None              # the writers' default channel, not the bus's name
        if self.plant_time:             # never before the frame logged last
            self._last = max(self._t + min(self._n, 999) * 1e-6, self._last)
            msg.timestamp = LOCKSTEP_EPOCH + self._last
            self._n += 1
        else:
            msg.timestamp = time.time()
        first = self._candump.last_timestamp
        if (len(self._writers) != 1 or first is None or msg.is_extended_id
                or msg.is_error_frame or msg.is_remote_frame or msg.is_fd):
            self._write_all(msg)
            return
        # bus.log alone and a plain frame (every frame of a run): CandumpWriter's line, here.
        timestamp = msg.timestamp
        if timestamp < first:
            timestamp = first            # python-can's rule: never before the first frame
        self.frames += 1
        head = self._heads.get(msg.arbitration_id)
        if head is None:                 # ") can0 181#": once per ID
            head = self._heads[msg.arbitration_id] = f") {_LOG_CHANNEL} {msg.arbitration_id:03X}#"
        try:
            self._text_write(f"({timestamp:f}{head}{msg.data.hex().upper()}"
                             f"{' R' if msg.is_rx else ' T'}\n")
        except (OSError, ValueError) as exc:
            _failed(self, exc)

    def write_text(self, text: str) -> None:
        """bus.log lines formatted by the compiled lockstep cycle (qcar.hil.fastcycle), which
        counts its frames in :attr:`frames` itself."""
        if text:
            try:
                self._text_write(text)
            except (OSError, ValueError) as exc:
                _failed(self, exc)

    @_guarded
    def _write_all(self, msg: can.Message) -> None:
        error = None
        for writer in list(self._writers):
            try:
                writer.on_message_received(msg)
            except (OSError, ValueError) as exc:
                error = error or exc
                if writer.file is not self._text:   # .asc/.blf: cut where it failed
                    self._writers.remove(writer)
                    self._dead.append(writer)
        self.frames += 1
        if error is not None:
            raise error

    def drain(self, bus: can.BusABC, timeout: float = 0.0) -> int:
        """Log every frame waiting on ``bus``; the first recv may wait ``timeout`` s."""
        n = 0
        msg = bus.recv(timeout)
        while msg is not None:
            self.write(msg)
            n += 1
            msg = bus.recv(0.0)
        return n

    @property
    def complete(self) -> bool:
        """bus.log holds every frame logged (also after a failed write, once closed)."""
        return self._text.complete

    def close(self) -> None:
        """Flush and close every writer (each one, even if another fails)."""
        errors = []
        for writer in self._writers + self._dead:
            try:
                writer.stop()           # flushes and closes
            except (OSError, ValueError) as exc:
                errors.append(str(exc))
        if self.failed or errors:       # what is there stays readable: whole lines only
            for path in self.paths:
                if path.suffix != ".blf" and not (path.name == "bus.log" and self._text.complete):
                    trim_partial_line(path)
        if errors and self.failed is None:
            self.failed = f"{self.name}: {'; '.join(errors)}"
            raise LogWriteError(errno.EIO, self.failed)


class SignalTable:
    """A CSV file of numeric columns, one formatted line per row.

    A row is formatted as it comes (a few microseconds, the same every tick) instead of in
    blocks: a block write in the loop would stall a real-time tick by milliseconds. The file's
    buffer does the batching of the actual writes; :meth:`close` flushes.
    """

    def __init__(self, path: Path, columns: tuple[str, ...], log_dir: "LogDir | None" = None):
        self.path = Path(path)
        self.name = self.path.name
        self.columns = tuple(columns)
        self.rows = 0
        self.failed: str | None = None
        self.quiet = False
        # %.17g: the CSV holds the exact doubles, so a run can be replayed from its files.
        self._format = ",".join(["%.17g"] * len(columns)) + "\n"
        if log_dir is not None:
            self._file = log_dir.create(self.path.name, buffering=BLOCK)
        else:
            self._file = BlockFile(os.open(self.path, _EXCLUSIVE, 0o644), self.path.name)
        self._write = self._file.write
        self._write(",".join(self.columns) + "\n")

    def add(self, row: tuple) -> None:
        """Append one row (a tuple of len(columns) numbers)."""
        try:
            self._write(self._format % row)
        except (OSError, ValueError) as exc:     # the guarded rule, without a wrapper call
            _failed(self, exc)
            return
        self.rows += 1

    def add_text(self, text: str, rows: int) -> None:
        """``rows`` rows formatted as :meth:`add` formats them (by the compiled lockstep cycle)."""
        if not text:
            return
        try:
            self._write(text)
        except (OSError, ValueError) as exc:
            _failed(self, exc)
            return
        self.rows += rows

    def close(self) -> None:
        if not self._file.closed:
            try:
                self._file.close()
            except OSError as exc:
                if self.failed is None:
                    self.failed = f"{self.name}: {exc}"
                    raise LogWriteError(errno.EIO, self.failed) from exc
            finally:
                if self.failed and not self.complete:
                    trim_partial_line(self.path)

    @property
    def complete(self) -> bool:
        """The file holds every row added (also after a failed write, once closed)."""
        return self._file.complete

    def as_array(self) -> np.ndarray:
        """The rows written so far, read back (for tests and reports)."""
        return np.loadtxt(self.path, delimiter=",", skiprows=1, ndmin=2)


def write_summary(path: Path, summary: dict) -> None:
    """Write ``summary`` as JSON atomically (never a partial file at ``path``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)           # ours, from an earlier write that failed
    data = (json.dumps(summary, indent=2, sort_keys=False, default=_json_default) + "\n").encode()
    try:
        fd = os.open(tmp, _EXCLUSIVE, 0o644)
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"summary value {value!r} is not JSON-serialisable")

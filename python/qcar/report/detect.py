"""What a path given to ``qcar report`` is, told from its contents (not its name):

* a certificate: a JSON file whose ``format`` is a qcar μ certificate's;
* a stability map: the JSON file ``qcar campaign map`` writes beside its figure (``nonlinear`` and
  ``mu`` lists);
* a campaign: a directory holding ``campaign.json`` and ``chunks/`` (``qcar campaign run --out``);
* a HIL run: a directory holding ``summary.json`` with the run's ``ended``, ``gate`` and
  ``config`` (``qcar hil --log-dir``);
* a synthesis: a TOML controller file with ``[controller]`` and a ``[provenance]`` that names its
  method and weights (``qcar synth --out``).
"""
from __future__ import annotations

import json
import os
import stat
from pathlib import Path

from qcar.io.infiles import Kind, read_bytes

from .section import ReportError

__all__ = ["KINDS", "detect", "MAX_SNIFF_BYTES", "SUMMARY"]

KINDS = ("certificate", "campaign", "hil", "synthesis", "stability map")
# A certificate (with its proof) is at most 32 MiB, a controller file 16 MiB; more is none of them.
MAX_SNIFF_BYTES = 32 * 1024 * 1024
_INPUT = Kind("report input", "", MAX_SNIFF_BYTES)
SUMMARY = Kind("HIL run summary", "", 16 * 1024 * 1024)     # summary.json: a few kB
_WHAT = ("a μ certificate (qcar certify), campaign results (qcar campaign run --out), a HIL run directory "
         "(qcar hil --log-dir), a synthesised controller (qcar synth --out) or a stability map's JSON "
         "(qcar campaign map)")


def _is_file(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def detect(path) -> str:
    """The kind (one of KINDS) of ``path``; ReportError naming the path and what it holds else."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ReportError(f"{path}: no such file or directory") from None
    except OSError as e:
        raise ReportError(f"{path}: cannot read it ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        return _directory_kind(path)
    if not stat.S_ISREG(st.st_mode):
        raise ReportError(f"{path}: not a regular file or directory (a FIFO or device is refused unread)")
    if st.st_size > MAX_SNIFF_BYTES:
        raise ReportError(f"{path}: {st.st_size} bytes, more than any report input ({MAX_SNIFF_BYTES}); "
                          f"expected {_WHAT}")
    data = read_bytes(path, _INPUT, option="", error=ReportError)
    kind = _json_kind(data) or _toml_kind(data)
    if kind is None:
        raise ReportError(f"{path}: {_describe(data)}; expected {_WHAT}")
    return kind


def _directory_kind(path: Path) -> str:
    if _is_file(path / "campaign.json") and (path / "chunks").is_dir():
        return "campaign"
    summary = path / "summary.json"
    if _is_file(summary):
        try:
            s = json.loads(read_bytes(summary, SUMMARY, option="", error=ReportError).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            s = None
        if isinstance(s, dict) and {"ended", "gate", "config"} <= set(s):
            return "hil"
        raise ReportError(f"{summary}: not the summary of a qcar hil run (no 'ended', 'gate' and 'config')")
    names = sorted(p.name for p in path.iterdir())[:8]
    raise ReportError(f"{path}: a directory with neither campaign.json and chunks/ nor summary.json "
                      f"(holds {', '.join(names) or 'nothing'}); expected {_WHAT}")


def _json_kind(data: bytes) -> str | None:
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(doc, dict):
        return None
    if str(doc.get("format", "")).startswith("qcar-mu-certificate/"):
        return "certificate"
    if isinstance(doc.get("nonlinear"), list) and isinstance(doc.get("mu"), list):
        return "stability map"
    return None


def _toml_kind(data: bytes) -> str | None:
    import tomllib

    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return None
    prov = doc.get("provenance")
    if isinstance(doc.get("controller"), dict) and isinstance(prov, dict) and "method" in prov:
        return "synthesis"
    return None


def _describe(data: bytes) -> str:
    """What a file that is none of the kinds holds, in a few words."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        doc = None
    if isinstance(doc, dict):
        fmt = doc.get("format")
        return (f"JSON with format {fmt!r}" if fmt is not None else
                f"JSON with the entries {', '.join(sorted(map(str, doc))[:6]) or 'none'}")
    if doc is not None:
        return f"JSON {type(doc).__name__}, not an object"
    try:
        import tomllib

        doc = tomllib.loads(data.decode("utf-8"))
        if isinstance(doc.get("controller"), dict):
            return "a controller file without a synthesis's [provenance]"
        return f"TOML with the tables {', '.join(sorted(doc)[:6]) or 'none'}"
    except (UnicodeDecodeError, ValueError, RecursionError):
        return "neither JSON nor TOML"

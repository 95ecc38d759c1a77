"""μ certificates: produce, store, check — the gate before a controller goes on the loop.

A certificate records what was proved (the robust-stability analysis of a controller on a rig over
a payload range with an uncertainty spec) and what it was proved for: the rig's parameters (a hash
of their canonical TOML, so comments and formatting do not matter but every value does), the
controller, the mass range and the uncertainty. A digest over the whole content detects edits.
"""
from __future__ import annotations

import hashlib
import json
import math
from datetime import datetime, timezone
from pathlib import Path

__all__ = ["CertificateError", "rig_digest", "make_certificate", "save", "load", "check", "FORMAT"]

FORMAT = "qcar-mu-certificate/1"


class CertificateError(ValueError):
    """A certificate that is missing, malformed, edited or does not cover the run."""


def rig_digest(p) -> str:
    """SHA-256 of the rig's canonical parameter TOML (all values, no comments)."""
    return hashlib.sha256(p.to_toml().encode("utf-8")).hexdigest()


def _content_digest(cert: dict) -> str:
    body = {k: v for k, v in cert.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def make_certificate(p, rig_source: str, controller: str, analysis: dict) -> dict:
    """A certificate from a finished analysis (the dict `qcar mu --json` prints)."""
    import qcar

    cert = {
        "format": FORMAT,
        "tool": f"qcar {qcar.__version__}",
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "rig": {"source": rig_source, "params_sha256": rig_digest(p)},
        "controller": controller,
        "mass_range": [float(m) for m in analysis["mass_range"]],
        "uncertainty": {"param_unc": analysis["param_unc"], "input_unc": analysis["input_unc"],
                        "lfr": analysis["lfr"]},
        "mu_upper_peak": analysis["mu_upper_peak"],
        "mu_lower_peak": analysis["mu_lower_peak"],
        "margin": analysis["margin"],
        "critical_frequency": analysis["critical_frequency"],
        "robustly_stable": bool(analysis["robustly_stable"]),
    }
    cert["digest"] = _content_digest(cert)
    return cert


def save(cert: dict, path) -> None:
    """Writes atomically: a half-written certificate never exists."""
    from qcar.outfiles import atomic_write

    with atomic_write(path, "--out") as fh:
        fh.write(json.dumps(cert, indent=2) + "\n")


def load(path) -> dict:
    path = Path(path)
    try:
        cert = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CertificateError(f"{path}: no such certificate") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CertificateError(f"{path}: not a readable certificate ({e})") from None
    if not isinstance(cert, dict) or cert.get("format") != FORMAT:
        raise CertificateError(f"{path}: not a qcar μ certificate (format {FORMAT!r} expected)")
    missing = [k for k in ("rig", "controller", "mass_range", "mu_upper_peak", "robustly_stable", "digest")
               if k not in cert]
    if missing:
        raise CertificateError(f"{path}: certificate lacks {missing}")
    if cert["digest"] != _content_digest(cert):
        raise CertificateError(f"{path}: the certificate was edited after `qcar certify` wrote it (digest mismatch)")
    return cert


def _same_controller(a: str, b: str) -> bool:
    """velocity:-3000 and velocity:-3000.0 are the same controller."""
    from qcar.controllers import parse_controller_spec

    try:
        return parse_controller_spec(a).spec == parse_controller_spec(b).spec
    except ValueError:
        return a.strip() == b.strip()


def check(path, p, controller: str, m_C: float) -> dict:
    """The certificate at ``path`` if it covers rig ``p``, ``controller`` and mass ``m_C`` with μ < 1;
    otherwise CertificateError saying exactly what does not match."""
    cert = load(path)
    if cert["rig"].get("params_sha256") != rig_digest(p):
        raise CertificateError(f"{path}: certifies a different rig (parameters of {cert['rig'].get('source')!r}); "
                               "run `qcar certify` for this rig file")
    if not _same_controller(cert["controller"], controller):
        raise CertificateError(f"{path}: certifies controller {cert['controller']!r}, not {controller!r}")
    lo, hi = cert["mass_range"]
    if not lo <= m_C <= hi:
        raise CertificateError(f"{path}: certifies m_C in [{lo:g}, {hi:g}] kg; --mass {m_C:g} kg is outside")
    mu = cert["mu_upper_peak"]
    if mu is None or not math.isfinite(mu) or mu >= 1.0 or not cert["robustly_stable"]:
        shown = "infinite (nominally unstable)" if mu is None else f"{mu:.4g}"
        raise CertificateError(f"{path}: μ upper peak {shown} >= 1: the controller is NOT proved robustly stable "
                               "for this rig; the drive stays disabled")
    return cert

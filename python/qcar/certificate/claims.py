"""The claims of a μ certificate: what was proved and under which assumptions, its file format
and its schema (every type, range and size checked, read from a bounded regular file).

A certificate is evidence, not a ticket. It holds *claims* and an Ed25519 signature over them
(qcar.certificate.keys):

* ``rig``: the SHA-256 of the rig's canonical parameter TOML (comments and formatting do not
  matter, every value does) and the file it came from;
* ``controller``: the exact controller. Velocity feedback: the gain as a float, compared with
  ``==``, never after rounding. A state-space file: the SHA-256 of the controller exactly as it
  runs (:func:`controller_digest`: A, B, C, D, Ts, inputs, y_trim as loaded; comments and
  formatting do not matter, every value does) and the file it came from;
* ``loop``: the sample time Ts and the loop model the analysis used. Velocity feedback: the
  paper's continuous loop with a 1.5 Ts delay (zero-order hold and one cycle of latency,
  qcar.plant.linear.loop_delay_model, Padé order 1). A state-space controller: the sampled-data
  loop (qcar.uncertainty.discrete_closed_loop: ZOH, one sample of compute delay as z^-1, no Padé
  loop delay, μ on the unit circle);
* ``uncertainty``: qcar.uncertainty.UncertaintySpec's claims (payload range, spring/damper and
  actuator-input uncertainty, the LFR and its order, the friction model by name: "none" or the
  screening model; a file without the entry is friction-free), validated by the spec itself;
* ``analysis``: the frequency grid; ``safety``: the run's watchdog, sensor-loss limit and stop
  ramp (qcar.plant.run.SafetyLimits: the analysis assumes the drive stops within them);
* ``result``: the μ bounds and the verdict;
* ``proof``: why the verdict holds between the grid frequencies too (qcar.certificate.proof);
  with ``--friction absstab`` also ``proof.friction``, the friction's absolute-stability test as
  proved (its multiplier and its two covers), which the verification checks instead of re-running it;
* ``created`` and (optional) ``valid_until``: ISO 8601 times with a zone; a certificate without
  ``valid_until`` is bounded by the rig's maximum age only (qcar.certificate.policy);
* (optional) ``evidence``: a campaign's verdict of the same controller on the nonlinear rig
  (qcar.certificate.evidence), signed with the rest.
"""
from __future__ import annotations

import hashlib
import json
import math
from datetime import datetime

from qcar.plant.run import MAX_LIMIT_CYCLES, MAX_RAMP_RATE
from qcar.uncertainty import OMEGA_RANGE, UncertaintyError, UncertaintySpec, discrete_omega

__all__ = ["CertificateError", "FORMAT", "MAX_CERT_BYTES", "MAX_KEY_BYTES", "MAX_FREQS", "LOOP_DELAY",
           "SAMPLED_DATA_LOOP", "LOOP_MODELS", "OMEGA_RANGE", "PROOF_METHOD", "read_bounded", "rig_digest",
           "canonical", "claims_digest", "as_controller", "controller_digest", "controller_claims", "omega_range",
           "sample_time_mismatch", "design_point_mismatch", "check_time", "check_number", "check_integer",
           "check_text", "check_mass_range", "check_table", "proof_shapes", "check_schema", "load",
           "FRICTION_PROOF_METHOD", "EVIDENCE_METHOD", "GOOD_VERDICTS", "BAD_VERDICTS", "VERDICTS", "check_evidence_schema"]


FORMAT = "qcar-mu-certificate/3"
# The proof dominates the size: ~1.6 kB per frequency interval for the reduced LFR's 5x5 structure
# (~0.5 MB for velocity feedback), ~13 kB per interval for the paper LFR's 21x21; the covered friction
# test's proof adds its two covers (8.2 MB measured at 104.5-105.5 kg: 979 intervals of 9x9, 757 of
# 8x8; 1360 and 1275 intervals over 45-125 kg). Bigger: refused unread (and never signed:
# qcar.certificate.produce).
MAX_CERT_BYTES = 32 * 1024 * 1024
MAX_KEY_BYTES = 16 * 1024
# The loop models by the names this format gives them (claims.loop.model): velocity feedback on the
# paper's continuous loop, implemented by qcar.plant.linear.loop_delay_model, and the sampled-data
# loop of qcar.uncertainty.discrete_closed_loop. They are names in the file, compared as written.
LOOP_DELAY = {"model": "qcar.linear.loop_delay_model", "delay_Ts": 1.5, "pade_order": 1}
# The loop a state-space controller is analysed on, as the runtime runs it: the set-point held
# (ZOH) from the sample after the one it was computed from (one sample of compute delay, exact
# z^-1). There is no Padé model of the loop delay; only the physical actuator and sensor delays
# inside the continuous plant are Padé approximants (order ``physical_delay_pade_order``).
SAMPLED_DATA_LOOP = {"model": "qcar.uncertainty.discrete_closed_loop", "hold": "zoh",
                     "compute_delay_samples": 1, "pade_loop_delay": False,
                     "physical_delay_pade_order": 1}
LOOP_MODELS = {"velocity": LOOP_DELAY, "statespace": SAMPLED_DATA_LOOP}
MAX_FREQS = 2000


class CertificateError(ValueError):
    """A certificate that is missing, malformed, unsigned, forged or does not cover the run."""


def read_bounded(path, limit: int) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (no FIFO, device, directory):
    qcar.io.infiles, the reader of every input file."""
    from qcar.io.infiles import Kind, read_bytes

    return read_bytes(path, Kind("file", "", limit), error=CertificateError)


def rig_digest(p) -> str:
    """SHA-256 of the rig's canonical parameter TOML (all values, no comments)."""
    return hashlib.sha256(p.to_toml().encode("utf-8")).hexdigest()


def canonical(claims: dict) -> bytes:
    return json.dumps(claims, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode()


def claims_digest(claims: dict) -> bytes:
    """SHA-256 of the canonical claims (what is signed, and what the controller announces)."""
    return hashlib.sha256(canonical(claims)).digest()


def as_controller(controller):
    """A qcar.controllers controller (a bare number is a velocity-feedback gain)."""
    from qcar.plant.controllers import VelocityFeedback

    if isinstance(controller, (int, float)) and not isinstance(controller, bool):
        return VelocityFeedback(float(controller))
    return controller


def controller_digest(ctrl) -> str:
    """SHA-256 of a state-space controller exactly as it runs: A, B, C, D on all three sensor
    channels (as the runtime gets them), Ts, the inputs and y_trim, every float exact (JSON's
    shortest repr round-trips; -0.0 counts as 0.0). The file's comments, layout, description and
    the order of its inputs do not change what runs, so they do not change the digest."""
    import numpy as np

    def exact(a):
        return (np.asarray(a, dtype=float) + 0.0).tolist()   # + 0.0: -0.0 -> 0.0

    canon = {"A": exact(ctrl.A), "B": exact(ctrl.B), "C": exact(ctrl.C), "D": exact(ctrl.D),
             "Ts": float(ctrl.Ts) + 0.0, "inputs": list(ctrl.inputs), "y_trim": exact(ctrl.y_trim)}
    return hashlib.sha256(canonical(canon)).hexdigest()


def controller_claims(controller) -> dict:
    """claims.controller of a controller: velocity feedback by its gain, a state-space
    controller by :func:`controller_digest`; anything else cannot be certified."""
    from qcar.plant.controllers import DiscreteStateSpace, VelocityFeedback

    ctrl = as_controller(controller)
    if isinstance(ctrl, VelocityFeedback):
        return {"kind": "velocity", "gain": float(ctrl.R), "spec": f"velocity:{float(ctrl.R)!r}"}
    if isinstance(ctrl, DiscreteStateSpace):
        return {"kind": "statespace", "sha256": controller_digest(ctrl), "spec": str(ctrl.spec)[:256]}
    raise CertificateError(f"controller {getattr(ctrl, 'spec', ctrl)!r}: only velocity feedback "
                           "(velocity:R) and state-space files can be certified (the passive rig "
                           "needs no certificate)")


def omega_range(kind: str, Ts: float) -> list:
    """[lo, hi] rad/s of the analysis grid: the paper's 1..3000 for velocity feedback, 1 rad/s to
    just below Nyquist (qcar.uncertainty.discrete_omega) for the sampled-data loop."""
    if kind == "velocity":
        return list(OMEGA_RANGE)
    return [float(w) for w in discrete_omega(Ts, 2)]


def sample_time_mismatch(ctrl, Ts: float, name: str) -> str | None:
    """Why a state-space controller cannot run at ``Ts`` (None: it can)."""
    from qcar.plant.controllers import ControllerError, DiscreteStateSpace

    if not isinstance(ctrl, DiscreteStateSpace):
        return None
    try:
        ctrl.check_sample_time(Ts)
    except ControllerError:
        return (f"the controller's sample time Ts = {ctrl.Ts!r} s ({ctrl.spec}) differs from "
                f"{name} {Ts!r} s")
    return None


def design_point_mismatch(ctrl, params) -> str | None:
    """Why a state-space controller's design point y_trim is not a trim of this rig (None: it is).

    The μ analysis is about deviations from the trim; it proves nothing about a controller that
    starts far from it (its first command at rest would be D (y0 - y_trim)). A trim is the rig at
    rest: zero chassis acceleration and velocity, and the arm at its equilibrium angle phi0 of a
    mass in the rig's payload range. Each channel the controller reads may be off by its sensor's
    quantum (an offset the sensor cannot see). The first command at rest must be finite on the
    whole range too."""
    import numpy as np

    from qcar.plant.controllers import SENSOR_NAMES, DiscreteStateSpace
    from qcar.plant.linear import trim

    if not isinstance(ctrl, DiscreteStateSpace):
        return None
    lo_m, hi_m = float(params.payload.m_min), float(params.payload.m_max)
    phis = [trim(params, m).phi0 for m in np.linspace(lo_m, hi_m, 9)]   # (phi0 need not be monotonic)
    allowed = {"z_C_ddot": (0.0, 0.0), "z_C_dot": (0.0, 0.0), "phi": (min(phis), max(phis))}
    sensors = {"z_C_ddot": "acceleration", "phi": "arm_angle", "z_C_dot": "velocity"}
    for i, (name, value) in enumerate(zip(SENSOR_NAMES, ctrl.y_trim)):
        if not (np.any(ctrl.B[:, i]) or np.any(ctrl.D[:, i])):
            continue                  # a channel the controller does not read
        lo, hi = allowed[name]
        q = float(getattr(getattr(params.sensors, sensors[name]), "quantum", 0.0) or 0.0)
        if not lo - q <= value <= hi + q:
            return (f"the controller's design point y_trim {name} = {float(value)!r} ({ctrl.spec}) is not a trim "
                    f"of this rig: allowed [{lo - q:.6g}, {hi + q:.6g}] (the rig at rest, payload "
                    f"{lo_m:g}..{hi_m:g} kg); the analysis proves nothing about a controller that starts there")
    with np.errstate(all="ignore"):
        first = [float(ctrl.D[0] @ (np.array([0.0, phi, 0.0]) - ctrl.y_trim)) for phi in (min(phis), max(phis))]
    if not all(np.isfinite(first)):
        return f"the controller's first command at rest ({ctrl.spec}) is not finite: {first}"
    return None


def check_time(v, where: str) -> datetime:
    """An ISO 8601 time with a zone (as certify writes ``created`` and ``valid_until``)."""
    check_text(v, where, 40)
    try:
        t = datetime.fromisoformat(v)
    except ValueError:
        t = None
    if t is None or t.tzinfo is None:
        raise CertificateError(f"{where} = {v!r}: must be an ISO 8601 time with a zone "
                               "(e.g. 2026-12-23T10:00:00+00:00)")
    return t


def check_number(v, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not lo <= v <= hi:
        raise CertificateError(f"{where} = {v!r}: must be a finite number in [{lo:g}, {hi:g}]")
    return float(v)


def check_integer(v, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise CertificateError(f"{where} = {v!r}: must be an integer in [{lo}, {hi}]")
    return v


def check_text(v, where: str, limit: int = 256) -> str:
    if not isinstance(v, str) or len(v) > limit:
        raise CertificateError(f"{where}: must be a string of at most {limit} characters")
    return v


def check_mass_range(v, where: str) -> tuple:
    if not (isinstance(v, list) and len(v) == 2):
        raise CertificateError(f"{where} = {v!r}: must be [lo, hi] in kg")
    lo, hi = (check_number(m, where, 1e-3, 1e5) for m in v)
    if not lo < hi:
        raise CertificateError(f"{where} = {v!r}: need lo < hi")
    return lo, hi


def check_table(v, where: str, keys: set) -> dict:
    if not isinstance(v, dict) or set(v) != keys:
        got = sorted(v) if isinstance(v, dict) else type(v).__name__
        raise CertificateError(f"{where}: must have exactly the entries {sorted(keys)}, got {got}")
    return v


PROOF_METHOD = "qcar.robust.check_certificate: frequency intervals, each with D-G scalings"
MAX_INTERVALS = 20_000
MAX_CHANNELS = 64


def proof_shapes(n: int, rows: int, cols: int) -> dict:
    """name -> (dtype, shape) of the arrays of claims.proof (M is rows x cols)."""
    return {"omega": ("<f8", (n,)), "radius": ("<f8", (n,)), "beta": ("<f8", (n,)),
            "D_l": ("<c16", (n, rows, rows)), "D_r": ("<c16", (n, cols, cols)),
            "G": ("<c16", (n, cols, rows))}


# claims.proof.friction: the absolute-stability test's proof (qcar.uncertainty.check_covered re-checks it)
FRICTION_PROOF_METHOD = ("qcar.uncertainty.check_covered: a Zames-Falb multiplier, its frequency condition's "
                         "skew-mu cover and the friction loop's robstab cover")
MAX_TAPS = 64


def _check_proof_schema(proof, robustly_stable: bool) -> None:
    if proof is None:
        if robustly_stable:
            raise CertificateError("claims.proof: missing; a robustly stable claim must carry the "
                                   "proof (re-run `qcar certify`)")
        return
    friction = {"friction"} if isinstance(proof, dict) and "friction" in proof else set()
    _check_cover_schema(proof, "claims.proof", friction)
    if friction:
        _check_friction_proof_schema(proof["friction"])


def _check_cover_schema(proof, where: str, extra: set = frozenset()) -> dict:
    """A frequency-interval cover as :func:`qcar.certificate.proof.proof_claims` writes it (with the
    entries ``extra`` besides): every array's base64 length from n_intervals, rows and cols."""
    import numpy as np

    shapes = proof_shapes(0, 0, 0)
    proof = check_table(proof, where, {"method", "mu_upper", "dt", "n_intervals", "rows", "cols"}
                        | set(shapes) | set(extra))
    if proof["method"] != PROOF_METHOD:
        raise CertificateError(f"{where}.method {proof['method']!r}: this qcar checks {PROOF_METHOD!r}")
    check_number(proof["mu_upper"], f"{where}.mu_upper", 0.0, 1e12)
    check_number(proof["dt"], f"{where}.dt", 0.0, 1.0)
    n = check_integer(proof["n_intervals"], f"{where}.n_intervals", 1, MAX_INTERVALS)
    rows = check_integer(proof["rows"], f"{where}.rows", 1, MAX_CHANNELS)
    cols = check_integer(proof["cols"], f"{where}.cols", 1, MAX_CHANNELS)
    for name, (dtype, shape) in proof_shapes(n, rows, cols).items():
        nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
        v = proof[name]
        if not isinstance(v, str) or len(v) != 4 * -(-nbytes // 3):
            raise CertificateError(f"{where}.{name}: must be base64 of {nbytes} bytes "
                                   f"({dtype} {shape})")
    return proof


def _check_friction_proof_schema(fp) -> None:
    """claims.proof.friction: the multiplier (m0 and its taps), the frequency condition's cover
    with its level and fixed blocks, the friction loop's robust-stability cover with its margin."""
    where = "claims.proof.friction"
    fp = check_table(fp, where, {"method", "multiplier", "frequency_condition", "stability"})
    if fp["method"] != FRICTION_PROOF_METHOD:
        raise CertificateError(f"{where}.method {fp['method']!r}: this qcar checks {FRICTION_PROOF_METHOD!r}")
    m = check_table(fp["multiplier"], f"{where}.multiplier", {"m0", "causal", "anticausal"})
    check_number(m["m0"], f"{where}.multiplier.m0", 0.0, 1e12)
    for side in ("causal", "anticausal"):
        taps = m[side]
        if not (isinstance(taps, list) and len(taps) <= MAX_TAPS):
            raise CertificateError(f"{where}.multiplier.{side}: must be a list of at most {MAX_TAPS} numbers")
        for j, c in enumerate(taps):
            check_number(c, f"{where}.multiplier.{side}[{j}]", -1e12, 1e12)
    fc = _check_cover_schema(fp["frequency_condition"], f"{where}.frequency_condition", {"level", "fixed"})
    check_number(fc["level"], f"{where}.frequency_condition.level", 0.0, 1.0)
    fixed = fc["fixed"]
    if not (isinstance(fixed, list) and 1 <= len(fixed) <= MAX_CHANNELS and all(isinstance(x, bool) for x in fixed)):
        raise CertificateError(f"{where}.frequency_condition.fixed: must be a list of 1..{MAX_CHANNELS} "
                               "true/false (one per block, the performance block last)")
    st = _check_cover_schema(fp["stability"], f"{where}.stability", {"margin"})
    check_number(st["margin"], f"{where}.stability.margin", 0.0, 1e12)


def check_schema(cert, where: str) -> dict:
    """The claims of a structurally valid certificate (every type, range and size checked)."""
    cert = check_table(cert, where, {"format", "claims", "signature"})
    if cert["format"] != FORMAT:
        raise CertificateError(f"{where}: format {cert['format']!r}; this qcar reads {FORMAT!r} "
                               "(re-run `qcar certify --key ...`)")
    sig = check_table(cert["signature"], f"{where}: signature", {"alg", "key_id", "value"})
    if sig["alg"] != "ed25519":
        raise CertificateError(f"{where}: signature.alg {sig['alg']!r}: only ed25519")
    check_text(sig["key_id"], f"{where}: signature.key_id", 16)
    check_text(sig["value"], f"{where}: signature.value", 100)
    entries = {"tool", "created", "rig", "controller", "loop", "uncertainty", "analysis", "safety",
               "result", "proof"}
    c = cert["claims"]
    optional = {k for k in ("valid_until", "evidence") if isinstance(c, dict) and k in c}
    check_table(c, f"{where}: claims", entries | optional)
    check_text(c["tool"], "claims.tool")
    check_time(c["created"], "claims.created")
    if "valid_until" in c:            # (its order with created is the gate's check: policy)
        check_time(c["valid_until"], "claims.valid_until")
    rig = check_table(c["rig"], "claims.rig", {"source", "params_sha256"})
    check_text(rig["source"], "claims.rig.source")
    check_text(rig["params_sha256"], "claims.rig.params_sha256", 64)
    kind = _check_controller_schema(c["controller"])
    model = LOOP_MODELS[kind]
    loop = check_table(c["loop"], "claims.loop", {"Ts"} | set(model))
    Ts = check_number(loop["Ts"], "claims.loop.Ts", 1e-6, 1.0)
    for name, value in model.items():    # the values are compared with the runtime's (coverage)
        if type(loop[name]) is not type(value):
            raise CertificateError(f"claims.loop.{name} = {loop[name]!r}: must be of type "
                                   f"{type(value).__name__}")
    _check_uncertainty_schema(c["uncertainty"])
    an = check_table(c["analysis"], "claims.analysis", {"freqs", "omega_range"})
    check_integer(an["freqs"], "claims.analysis.freqs", 20, MAX_FREQS)
    if an["omega_range"] != omega_range(kind, Ts):
        raise CertificateError(f"claims.analysis.omega_range must be {omega_range(kind, Ts)} for "
                               f"a {kind} controller at Ts = {Ts!r} s")
    safety = check_table(c["safety"], "claims.safety",
                    {"watchdog_cycles", "sensor_loss_cycles", "ramp_rate_N_per_s"})
    check_integer(safety["watchdog_cycles"], "claims.safety.watchdog_cycles", 1, MAX_LIMIT_CYCLES)
    check_integer(safety["sensor_loss_cycles"], "claims.safety.sensor_loss_cycles", 1, MAX_LIMIT_CYCLES)
    check_number(safety["ramp_rate_N_per_s"], "claims.safety.ramp_rate_N_per_s", 1e-6, MAX_RAMP_RATE)
    res = check_table(c["result"], "claims.result",
                 {"mu_upper_peak", "mu_lower_peak", "critical_frequency", "robustly_stable"})
    for name in ("mu_upper_peak", "mu_lower_peak", "critical_frequency"):
        if res[name] is not None:
            check_number(res[name], f"claims.result.{name}", 0.0, 1e12)
    if not isinstance(res["robustly_stable"], bool):
        raise CertificateError(f"claims.result.robustly_stable = {res['robustly_stable']!r}: "
                               "must be true or false")
    _check_proof_schema(c["proof"], res["robustly_stable"])
    if "evidence" in c:
        check_evidence_schema(c["evidence"])
    return c


# ---- claims.evidence: a campaign verdict on the nonlinear rig (qcar.certificate.evidence checks its binding)
EVIDENCE_METHOD = "qcar.campaign: nonlinear runs of the certified set, the run verdict after a quiet road"
GOOD_VERDICTS = ("settled", "decaying")
BAD_VERDICTS = ("limit cycle", "growing", "diverged", "not judged")
VERDICTS = GOOD_VERDICTS + BAD_VERDICTS
MAX_ROADS = 256
MAX_RUNS = 10 ** 9
_EVIDENCE_KEYS = {"method", "campaign", "rig", "controller", "uncertainty", "sampling", "roads", "max_bump_m",
                  "run", "runs", "verdicts"}
_EVIDENCE_RUN = {"duration", "settle", "Ts", "dt", "solver"}


def check_evidence_schema(ev) -> dict:
    """claims.evidence with every type, range and size checked."""
    ev = check_table(ev, "claims.evidence", _EVIDENCE_KEYS)
    if ev["method"] != EVIDENCE_METHOD:
        raise CertificateError(f"claims.evidence.method {ev['method']!r}: this qcar checks {EVIDENCE_METHOD!r}")
    camp = check_table(ev["campaign"], "claims.evidence.campaign", {"name", "digest", "results_sha256"})
    for k, n in (("name", 256), ("digest", 64), ("results_sha256", 64)):
        check_text(camp[k], f"claims.evidence.campaign.{k}", n)
    check_text(check_table(ev["rig"], "claims.evidence.rig", {"params_sha256"})["params_sha256"],
               "claims.evidence.rig.params_sha256", 64)
    ctrl = ev["controller"]
    if not (isinstance(ctrl, dict) and ctrl.get("kind") in ("velocity", "statespace")):
        raise CertificateError("claims.evidence.controller: must be a controller's claims (kind velocity or "
                               "statespace)")
    check_table(ctrl, "claims.evidence.controller",
                {"kind", "spec", "gain" if ctrl["kind"] == "velocity" else "sha256"})
    check_text(ctrl["spec"], "claims.evidence.controller.spec")
    if ctrl["kind"] == "velocity":
        check_number(ctrl["gain"], "claims.evidence.controller.gain", -1e7, 1e7)
    else:
        check_text(ctrl["sha256"], "claims.evidence.controller.sha256", 64)
    unc = check_table(ev["uncertainty"], "claims.evidence.uncertainty", {"mass_range", "param_unc", "input_unc", "lfr"})
    check_mass_range(unc["mass_range"], "claims.evidence.uncertainty.mass_range")
    check_number(unc["param_unc"], "claims.evidence.uncertainty.param_unc", 0.0, 1.0)
    check_number(unc["input_unc"], "claims.evidence.uncertainty.input_unc", 0.0, 1.0)
    check_text(unc["lfr"], "claims.evidence.uncertainty.lfr", 16)
    smp = check_table(ev["sampling"], "claims.evidence.sampling", {"samples", "corners", "seed", "input"})
    if not isinstance(smp["input"], bool):
        raise CertificateError(f"claims.evidence.sampling.input = {smp['input']!r}: must be true or false")
    check_integer(smp["samples"], "claims.evidence.sampling.samples", 0, MAX_RUNS)
    check_integer(smp["corners"], "claims.evidence.sampling.corners", 0, 1024)
    check_integer(smp["seed"], "claims.evidence.sampling.seed", 0, 2 ** 63)
    roads = ev["roads"]
    if not (isinstance(roads, list) and 1 <= len(roads) <= MAX_ROADS):
        raise CertificateError(f"claims.evidence.roads: must be a list of 1..{MAX_ROADS} roads")
    for i, r in enumerate(roads):
        r = check_table(r, f"claims.evidence.roads[{i}]", {"spec", "seed", "peak_m"})
        check_text(r["spec"], f"claims.evidence.roads[{i}].spec")
        if r["seed"] is not None:
            check_integer(r["seed"], f"claims.evidence.roads[{i}].seed", 0, 2 ** 63)
        check_number(r["peak_m"], f"claims.evidence.roads[{i}].peak_m", 0.0, 10.0)
    check_number(ev["max_bump_m"], "claims.evidence.max_bump_m", 0.0, 10.0)
    run = check_table(ev["run"], "claims.evidence.run", _EVIDENCE_RUN)
    for k in ("duration", "settle", "Ts", "dt"):
        check_number(run[k], f"claims.evidence.run.{k}", 0.0, 1e5)
    check_text(run["solver"], "claims.evidence.run.solver", 32)
    check_integer(ev["runs"], "claims.evidence.runs", 1, MAX_RUNS)
    counts = check_table(ev["verdicts"], "claims.evidence.verdicts", set(VERDICTS))
    for k in VERDICTS:
        check_integer(counts[k], f"claims.evidence.verdicts[{k!r}]", 0, MAX_RUNS)
    return ev



# UncertaintySpec's field -> the claims' entry
_CLAIMED = {"m_range": "mass_range", "eta_c": "param_unc", "eta_d": "param_unc", "input_unc": "input_unc",
            "lfr": "lfr", "order": "order", "friction": "friction"}
_UNCERTAINTY_KEYS = {"mass_range", "param_unc", "input_unc", "lfr", "order"}


def _check_uncertainty_schema(unc) -> UncertaintySpec:
    """claims.uncertainty: the types here, the values by UncertaintySpec (the one validator). The
    friction entry names the friction model; a certificate made before it has none (friction-free)."""
    keys = _UNCERTAINTY_KEYS | ({"friction"} if isinstance(unc, dict) and "friction" in unc else set())
    unc = check_table(unc, "claims.uncertainty", keys)
    if "friction" in unc:
        check_text(unc["friction"], "claims.uncertainty.friction", 64)
    check_mass_range(unc["mass_range"], "claims.uncertainty.mass_range")
    check_number(unc["param_unc"], "claims.uncertainty.param_unc")
    check_number(unc["input_unc"], "claims.uncertainty.input_unc")
    check_text(unc["lfr"], "claims.uncertainty.lfr", 16)
    check_integer(unc["order"], "claims.uncertainty.order", -2 ** 31, 2 ** 31)
    try:
        return UncertaintySpec.from_claims(unc)
    except UncertaintyError as exc:
        raise CertificateError(f"claims.uncertainty.{_CLAIMED[exc.field]} = {exc.value!r}: {exc.reason}") from None


def _check_controller_schema(ctrl) -> str:
    """The kind of a valid claims.controller: velocity {gain} or statespace {sha256}."""
    kind = ctrl.get("kind") if isinstance(ctrl, dict) else None
    if kind not in LOOP_MODELS:
        raise CertificateError(f"claims.controller.kind {kind!r}: 'velocity' or 'statespace'")
    if kind == "velocity":
        check_table(ctrl, "claims.controller", {"kind", "gain", "spec"})
        check_number(ctrl["gain"], "claims.controller.gain", -1e7, 1e7)
    else:
        check_table(ctrl, "claims.controller", {"kind", "sha256", "spec"})
        digest = ctrl["sha256"]
        if not (isinstance(digest, str) and len(digest) == 64
                and all(ch in "0123456789abcdef" for ch in digest)):
            raise CertificateError(f"claims.controller.sha256 = {digest!r}: must be 64 lowercase "
                                   "hex digits")
    check_text(ctrl["spec"], "claims.controller.spec")
    return kind


def _no_constants(name):
    raise ValueError(f"{name} is not JSON")


def load(path) -> dict:
    """The certificate at ``path``: a bounded regular file, strict JSON, the schema above."""
    data = read_bounded(path, MAX_CERT_BYTES)
    try:
        cert = json.loads(data.decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CertificateError(f"{path}: not a readable certificate ({exc})") from None
    check_schema(cert, str(path))
    return cert

"""What a rig's gate demands of a μ certificate (:class:`Policy`: trusted keys, the minimum
uncertainty and friction model, the maximum age) and the check of a certificate against a run
(:func:`check`).

:func:`check` refuses, with the reason, anything that is not exactly covered: a file that is not
a regular file of bounded size, a schema violation (types, sizes, finite numbers), a signature
by a key the rig does not trust, claims about another rig, controller, Ts or safety options, a
controller whose design point is no trim of the rig, an uncertainty smaller than the rig's
required minimum, a friction model below the rig's (by default: a friction-free proof), a mass
outside the range, μ >= 1, an expired or too old certificate -- and then re-verifies the proof
itself (qcar.certificate.proof.verify_proof). :func:`refusals` is the part that needs no file:
``qcar certify`` asks it about the claims it is about to sign, so the certifier and the gate
cannot disagree.

The gate file ``RIG.gate.toml`` next to the rig file::

    trusted_keys = ["lab.pub"]          # paths relative to this file
    weaker_than_defaults = false        # must be true for a [minimum] below the defaults
    [minimum]
    param_unc = 0.1                     # default 0
    input_unc = 0.05                    # default 0.05
    mass_range = [45.0, 125.0]          # default: the rig's payload range
    friction = "screening"              # default "screening" ("none" for friction.model = "none");
                                        # "none" < "screening" < "absstab"
    [maximum]
    age_days = 365                      # default 365
    [require]
    nonlinear_evidence = false          # default false: true refuses a certificate without
                                        # claims.evidence (qcar.certificate.evidence)
    min_runs = 100                      # (with nonlinear_evidence) the evidence's runs at least
    max_bump_m = 0.05                   # (with nonlinear_evidence) its largest bump at least [m]

``[minimum] friction`` is what the proof must cover of the strut's stick-slip friction, read from
claims.uncertainty.friction by :data:`FRICTION_LEVEL_OF_CLAIM`: "none" takes a friction-free proof
(``--friction off``, or a certificate made before the entry existed), "screening" the
strut-damping screening model (``--friction on``, what ``qcar mu`` assumes by default, hence the
default; "none" for a rig without strut friction, ``friction.model = "none"``), "absstab" the
screening and an absolute-stability test of the switching between stick and slip proved over the
certified set (``--friction absstab``; a test gridded at three masses, as older certificates name
it, counts as the screening). A refusal names the certificate's model, the required level, the gate file and how
to get there.

A policy that asks less than the defaults (a lower uncertainty, a narrower mass range, a friction
model below the screening, a longer age) is refused unless the file says
``weaker_than_defaults = true``; then every run warns and the summary records it
(:attr:`Policy.weakened`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

import tomllib

from qcar.io.exactnum import exact
from qcar.plant.run import RunConditions
from qcar.uncertainty.spec import FRICTION_CLAIMS

from .claims import (
    LOOP_MODELS,
    MAX_KEY_BYTES,
    CertificateError,
    check_integer,
    check_mass_range,
    check_number,
    check_time,
    controller_digest,
    design_point_mismatch,
    load,
    read_bounded,
    rig_digest,
    sample_time_mismatch,
)
from .evidence import evidence_refusals
from .keys import load_public_keys, verify_signature
from .proof import verify_proof

__all__ = ["Policy", "check", "verify", "refusals", "uncertainty_refusals", "binding_refusals", "DEFAULT_MIN_PARAM_UNC",
           "DEFAULT_MIN_INPUT_UNC", "DEFAULT_MAX_AGE_DAYS", "CLOCK_SKEW", "FRICTION_LEVELS", "FRICTION_LEVEL_OF_CLAIM",
           "DEFAULT_MIN_FRICTION", "friction_level", "default_min_friction"]

DEFAULT_MIN_PARAM_UNC = 0.0
DEFAULT_MIN_INPUT_UNC = 0.05     # what qcar mu assumes by default (the paper's input weight)
DEFAULT_MAX_AGE_DAYS = 365.0
MAX_AGE_DAYS = 36500.0           # the largest [maximum] age_days a gate file may give
CLOCK_SKEW = timedelta(minutes=10)   # a certificate "created" this far in the future is still taken

# What the proof covers of the strut friction, weakest first ([minimum] friction of the gate file).
FRICTION_LEVELS = ("none", "screening", "absstab")
DEFAULT_MIN_FRICTION = "screening"    # what qcar mu and qcar certify assume by default (--friction on)
# (a rig without strut friction, friction.model = "none", can only be proved friction-free: its default is "none")
# claims.uncertainty.friction (the model and its test by name) -> its level; a new friction test is
# one entry here. A certificate without the entry is friction-free.
FRICTION_LEVEL_OF_CLAIM = {
    FRICTION_CLAIMS[False]: "none",
    FRICTION_CLAIMS[True]: "screening",
    # the test at three masses only proves nothing between them: no more than the screening
    f"{FRICTION_CLAIMS[True]}+zames-falb-gridded": "screening",
    f"{FRICTION_CLAIMS[True]}+zames-falb-covered": "absstab",
}
# how to get a certificate of each level
_FRICTION_OPTION = {"none": "off", "screening": "on", "absstab": "absstab"}
_FRICTION_MEANING = {"none": "'none': friction-free", "screening": "'screening': the friction screening only",
                     "absstab": "'absstab': the screening and the absolute-stability test"}
# what a proof of each level leaves out (a refusal says it)
_FRICTION_GAP = {"none": "the proof leaves out what the strut's stick-slip friction can do to the loop",
                 "screening": "the proof has no absolute-stability test of the switching between stick and slip"}


def friction_level(name: str) -> str:
    """The level (FRICTION_LEVELS) of claims.uncertainty.friction ``name``. A name this table does
    not list counts for no more than what its first part surely proves (the screening, or nothing):
    the gate never credits a test it does not know."""
    if name in FRICTION_LEVEL_OF_CLAIM:
        return FRICTION_LEVEL_OF_CLAIM[name]
    return "screening" if name.startswith(FRICTION_CLAIMS[True] + "+") else "none"


def _rank(level: str) -> int:
    return FRICTION_LEVELS.index(level)


def default_min_friction(params) -> str:
    """The default [minimum] friction of a rig: the screening, or "none" for a rig without strut
    friction (qcar mu and qcar certify analyse it friction-free only)."""
    return "none" if params.friction.model == "none" else DEFAULT_MIN_FRICTION


@dataclass(frozen=True)
class Policy:
    """What the rig requires of a certificate: trusted keys, the minimum uncertainty and the
    maximum age.

    From ``RIG.gate.toml`` next to the rig file (see the module docstring) and ``--trust
    KEY.pub``. The minimum defaults to what ``qcar mu`` assumes by default: the rig's whole payload
    range, input uncertainty 0.05, no parameter uncertainty, the friction screening (none on a rig
    without strut friction); the maximum age to a year.
    """

    keys: tuple = ()                # Ed25519PublicKey objects
    min_param_unc: float = DEFAULT_MIN_PARAM_UNC
    min_input_unc: float = DEFAULT_MIN_INPUT_UNC
    min_mass_range: tuple | None = None   # None: the rig's payload.m_min:m_max
    max_age_days: float = DEFAULT_MAX_AGE_DAYS
    min_friction: str = DEFAULT_MIN_FRICTION   # a FRICTION_LEVELS entry
    default_friction: str = DEFAULT_MIN_FRICTION   # the rig's default of it (default_min_friction)
    source: str = "defaults"
    gate_file: str | None = None    # where the rig's gate file is (or would be)
    weakened: tuple = ()            # what the gate file asks less of than the defaults, one line each
    require_evidence: bool = False  # [require] nonlinear_evidence
    min_evidence_runs: int = 0      # [require] min_runs
    min_evidence_bump_m: float = 0.0   # [require] max_bump_m

    @classmethod
    def for_rig(cls, params, rig_path=None, trust=()) -> "Policy":
        keys = [k for p in trust for k in load_public_keys(p)]
        kw, source, gate_file = {}, "defaults", None
        if rig_path is not None:
            path = Path(rig_path).with_suffix(".gate.toml")
            gate_file = str(path)
            if os.path.lexists(path):  # a dangling link, a directory or a FIFO is an error, not absent
                if not os.path.exists(path):
                    raise CertificateError(f"{path}: a symbolic link to {os.readlink(path)!r}, which does "
                                           "not exist")
                source = gate_file
                kw, listed = _read_gate_file(path, params)
                keys += [k for name in listed for k in load_public_keys(path.parent / name)]
        lo, hi = params.payload.m_min, params.payload.m_max
        kw.setdefault("min_mass_range", (float(lo), float(hi)))
        kw["default_friction"] = default_min_friction(params)
        kw.setdefault("min_friction", kw["default_friction"])
        return cls(keys=tuple(keys), source=source, gate_file=gate_file, **kw)

    def setting(self, table: str, name: str) -> str:
        """Where the rig's gate sets ``[table] name``: for the messages that name it."""
        if self.source != "defaults":
            return f"`[{table}] {name}` in {self.source}"
        where = self.gate_file or "RIG.gate.toml next to the --rig file"
        return f"`[{table}] {name}` of the rig's gate (default; set it in {where})"


_TOP = {"trusted_keys", "minimum", "maximum", "require", "weaker_than_defaults"}
_MINIMUM = {"param_unc", "input_unc", "mass_range", "friction"}
_MAXIMUM = {"age_days"}
_REQUIRE = {"nonlinear_evidence", "min_runs", "max_bump_m"}
MAX_EVIDENCE_RUNS = 10_000_000


def _table(data: dict, name: str, allowed: set, path) -> dict:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise CertificateError(f"{path}: {name} = {value!r}: must be a table [{name}] with "
                               f"{', '.join(sorted(allowed))}")
    unknown = set(value) - allowed
    if unknown:
        raise CertificateError(f"{path}: [{name}] {', '.join(sorted(unknown))}: unknown; allowed: "
                               f"{', '.join(sorted(allowed))}")
    return value


def _read_gate_file(path: Path, params):
    """(Policy keyword arguments, listed key files) of the gate file at ``path``."""
    try:
        data = tomllib.loads(read_bounded(path, MAX_KEY_BYTES).decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CertificateError(f"{path}: not a readable gate file ({exc})") from None
    unknown = set(data) - _TOP
    if unknown:
        raise CertificateError(f"{path}: unknown entries {sorted(unknown)}; allowed: "
                               "trusted_keys, weaker_than_defaults, [minimum], [maximum], [require]")
    listed = data.get("trusted_keys", [])
    if not (isinstance(listed, list) and all(isinstance(k, str) for k in listed)):
        raise CertificateError(f"{path}: trusted_keys = {listed!r}: must be a list of key file names")
    marked = data.get("weaker_than_defaults", False)
    if not isinstance(marked, bool):
        raise CertificateError(f"{path}: weaker_than_defaults = {marked!r}: must be true or false")
    minimum = _table(data, "minimum", _MINIMUM, path)
    maximum = _table(data, "maximum", _MAXIMUM, path)
    kw = {}
    for name, key in (("param_unc", "min_param_unc"), ("input_unc", "min_input_unc")):
        if name in minimum:
            kw[key] = check_number(minimum[name], f"{path}: minimum.{name}", 0.0, 1.0)
    if "mass_range" in minimum:
        kw["min_mass_range"] = check_mass_range(minimum["mass_range"], f"{path}: minimum.mass_range")
    if "friction" in minimum:
        kw["min_friction"] = _check_friction_level(minimum["friction"], path)
    if "age_days" in maximum:
        kw["max_age_days"] = check_number(maximum["age_days"], f"{path}: maximum.age_days", 0.0,
                                          MAX_AGE_DAYS)
    kw.update(_read_require(_table(data, "require", _REQUIRE, path), path))
    weaker = _weaker(kw, params)
    if weaker and not marked:
        raise CertificateError(f"{path}: {'; '.join(weaker)}: this gate would accept certificates "
                               "the default gate refuses; if that is meant, say so with "
                               "weaker_than_defaults = true (every run then warns)")
    kw["weakened"] = tuple(f"{line} ({path}, weaker_than_defaults = true)" for line in weaker)
    return kw, listed


def _check_friction_level(value, path) -> str:
    if not (isinstance(value, str) and value in FRICTION_LEVELS):
        raise CertificateError(f"{path}: minimum.friction = {value!r}: allowed are "
                               f"{', '.join(repr(v) for v in FRICTION_LEVELS)} (weakest first)")
    return value


def _read_require(require: dict, path) -> dict:
    """Policy keyword arguments of the [require] table (what it asks beyond the μ proof)."""
    kw = {}
    wanted = require.get("nonlinear_evidence", False)
    if not isinstance(wanted, bool):
        raise CertificateError(f"{path}: require.nonlinear_evidence = {wanted!r}: must be true or false")
    kw["require_evidence"] = wanted
    if "min_runs" in require:
        kw["min_evidence_runs"] = check_integer(require["min_runs"], f"{path}: require.min_runs", 1,
                                                MAX_EVIDENCE_RUNS)
    if "max_bump_m" in require:
        kw["min_evidence_bump_m"] = check_number(require["max_bump_m"], f"{path}: require.max_bump_m", 0.0, 1.0)
    given = sorted(set(require) - {"nonlinear_evidence"})
    if given and not wanted:
        raise CertificateError(f"{path}: [require] {', '.join(given)} without nonlinear_evidence = true: "
                               "they are requirements on the evidence; set nonlinear_evidence = true")
    return kw


def _weaker(kw: dict, params) -> list[str]:
    """What the gate file's settings ask less of than the defaults, one line each."""
    out = []
    # (param_unc cannot go below its default 0: the range check refuses it)
    if kw.get("min_input_unc", DEFAULT_MIN_INPUT_UNC) < DEFAULT_MIN_INPUT_UNC:
        out.append(f"[minimum] input_unc = {kw['min_input_unc']:g} is below the default "
                   f"{DEFAULT_MIN_INPUT_UNC:g}")
    if "min_mass_range" in kw:
        lo, hi = kw["min_mass_range"]
        plo, phi = float(params.payload.m_min), float(params.payload.m_max)
        if lo > plo or hi < phi:
            out.append(f"[minimum] mass_range = [{lo:g}, {hi:g}] kg is narrower than the default, "
                       f"the rig's payload range [{plo:g}, {phi:g}] kg")
    default = default_min_friction(params)
    if _rank(kw.get("min_friction", default)) < _rank(default):
        out.append(f"[minimum] friction = {kw['min_friction']!r} is below the default "
                   f"{default!r} (a proof that leaves out the strut's stick-slip friction)")
    if kw.get("max_age_days", DEFAULT_MAX_AGE_DAYS) > DEFAULT_MAX_AGE_DAYS:
        out.append(f"[maximum] age_days = {kw['max_age_days']:g} is above the default "
                   f"{DEFAULT_MAX_AGE_DAYS:g}")
    return out


def uncertainty_refusals(unc: dict, policy: Policy) -> list[str]:
    """Why the gate refuses claims.uncertainty ``unc`` under ``policy`` (empty: it does not)."""
    why = []
    lo, hi = unc["mass_range"]
    mlo, mhi = policy.min_mass_range
    if lo > mlo or hi < mhi:
        why.append(f"mass range [{lo:g}, {hi:g}] kg is narrower than the rig requires "
                   f"[{mlo:g}, {mhi:g}] kg ({policy.setting('minimum', 'mass_range')})")
    if unc["param_unc"] < policy.min_param_unc:
        why.append(f"param_unc {unc['param_unc']:g} is less than the rig requires (param_unc >= "
                   f"{policy.min_param_unc:g}: {policy.setting('minimum', 'param_unc')})")
    if unc["input_unc"] < policy.min_input_unc:
        why.append(f"input_unc {unc['input_unc']:g} is less than the rig requires (input_unc >= "
                   f"{policy.min_input_unc:g}: {policy.setting('minimum', 'input_unc')})")
    why += _friction_refusals(unc, policy)
    return why


def _friction_refusals(unc: dict, policy: Policy) -> list[str]:
    """Why the friction model of claims.uncertainty ``unc`` is below what ``policy`` requires."""
    name = unc.get("friction", FRICTION_CLAIMS[False])
    level, need = friction_level(name), policy.min_friction
    if _rank(level) >= _rank(need):
        return []
    shown = repr(name) if "friction" in unc else "none (the certificate has no friction entry)"
    fix = f"certify it with `--friction {_FRICTION_OPTION[need]}`"
    if need == "absstab":
        fix += " (velocity feedback only)"
    if _rank(level) < _rank(policy.default_friction):   # (the default gate asks for more: say how to weaken it)
        where = policy.gate_file or "RIG.gate.toml next to the --rig file"
        fix += (f", or, if this rig may run on such a proof, set [minimum] friction = {level!r} with "
                f"weaker_than_defaults = true in {where}")
    else:
        fix += f", or lower {policy.setting('minimum', 'friction')}"
    return [f"friction model {shown} ({_FRICTION_MEANING[level]}) is less than the rig requires "
            f"(friction >= {need!r}: {policy.setting('minimum', 'friction')}): {_FRICTION_GAP[level]}; {fix}"]


def _age_refusals(c: dict, policy: Policy, now: datetime) -> list[str]:
    created = check_time(c["created"], "claims.created")
    why = []
    if created > now + CLOCK_SKEW:
        why.append(f"created {c['created']} is in the future (this machine's clock: "
                   f"{now.isoformat(timespec='seconds')})")
    age = now - created
    if age > timedelta(days=policy.max_age_days):
        why.append(f"created {c['created']}, {age.total_seconds() / 86400:.1f} days ago: older "
                   f"than the rig allows ({policy.max_age_days:g} days, "
                   f"{policy.setting('maximum', 'age_days')}); certify it anew")
    if "valid_until" in c:
        until = check_time(c["valid_until"], "claims.valid_until")
        if not until > created:
            why.append(f"claims.valid_until {c['valid_until']} is not after claims.created {c['created']}")
        elif now > until:
            why.append(f"expired: valid until {c['valid_until']} (claims.valid_until); certify it anew")
    return why


def refusals(c: dict, policy: Policy, run: RunConditions | None = None,
             now: datetime | None = None, minimum: bool = True) -> list[str]:
    """Why the gate refuses schema-checked claims ``c`` (empty: it does not): the rig's minimum
    uncertainty and its [require]ments (unless ``minimum`` is False), the verdict, the age, the
    nonlinear evidence's binding and, with ``run``, everything the run must match.
    ``qcar certify`` asks this (without a run) of the claims it is about to sign."""
    why = [] if run is None else _run_refusals(c, run)
    if minimum:
        why += uncertainty_refusals(c["uncertainty"], policy)
    res = c["result"]
    mu = res["mu_upper_peak"]
    if mu is None or mu >= 1.0 or not res["robustly_stable"]:
        shown = "infinite (nominally unstable)" if mu is None else f"{mu:.4g}"
        why.append(f"μ upper peak {shown} >= 1: the controller is NOT proved robustly stable "
                   "for this rig; the drive stays disabled")
    why += _age_refusals(c, policy, now or datetime.now(timezone.utc))
    why += evidence_refusals(c, policy if minimum else None)
    return why


def binding_refusals(c: dict, params, controller, Ts: float) -> list[str]:
    """Why claims ``c`` are not about this rig, this controller exactly and this sample time
    (empty: they are): what a run and a campaign must both match."""
    why = []
    if c["rig"]["params_sha256"] != rig_digest(params):
        why.append(f"certifies a different rig (parameters of {c['rig']['source']!r}); run "
                   "`qcar certify` for this rig file")
    why += _controller_coverage(c["controller"], controller, params, Ts)
    if c["loop"]["Ts"] != Ts:
        why.append(f"certifies Ts = {c['loop']['Ts']!r} s, the run has --Ts {Ts!r}")
    kind = c["controller"]["kind"]
    model = LOOP_MODELS[kind]
    if {k: c["loop"][k] for k in model} != model:
        why.append(f"assumes the loop model {c['loop']!r}; this runtime runs a {kind} controller "
                   f"as {model}")
    return why


def _run_refusals(c: dict, run: RunConditions) -> list[str]:
    """Why claims ``c`` do not cover ``run`` (empty: they do)."""
    why = binding_refusals(c, run.params, run.controller, run.Ts)
    if c["safety"] != run.safety():
        why.append(f"certifies the safety options {c['safety']}, the run has {run.safety()}")
    lo, hi = c["uncertainty"]["mass_range"]
    if not lo <= run.mass <= hi:
        why.append(f"certifies m_C in [{exact(lo)}, {exact(hi)}] kg; --mass {exact(run.mass)} kg is outside")
    return why


def _controller_coverage(cc: dict, ctrl, params, Ts: float) -> list[str]:
    """The run's controller must be exactly the certified one: the same kind, the gain ``==``
    or the same :func:`controller_digest`, and a state-space controller sampled at the run's Ts."""
    from qcar.plant.controllers import DiscreteStateSpace, VelocityFeedback

    shown = getattr(ctrl, "spec", ctrl)
    if cc["kind"] == "velocity":
        if isinstance(ctrl, VelocityFeedback) and ctrl.R == cc["gain"]:
            return []
        return [f"certifies controller velocity:{cc['gain']!r} exactly, not {shown!r}"]
    certified = f"the state-space controller {cc['spec']!r} (sha256 {cc['sha256'][:16]}...)"
    if not isinstance(ctrl, DiscreteStateSpace):
        return [f"certifies {certified}, not {shown!r}"]
    why = []
    digest = controller_digest(ctrl)
    if digest != cc["sha256"]:
        why.append(f"certifies {certified} exactly; the run's controller {shown!r} has sha256 "
                   f"{digest[:16]}...: some value differs (certify it anew)")
    for mismatch in (sample_time_mismatch(ctrl, Ts, "the run's --Ts"),
                     design_point_mismatch(ctrl, params)):
        if mismatch:
            why.append(mismatch)
    return why


def verify(path, policy: Policy, params, controller, Ts: float, run: RunConditions | None = None,
           minimum: bool = True) -> dict:
    """The claims of the certificate at ``path`` if it is signed by a trusted key, is about
    ``params``, ``controller`` and ``Ts`` exactly (and covers ``run``, if given), is in date, its
    nonlinear evidence (if any) is bound to it, meets the rig's minimum (unless ``minimum`` is
    False) and its proof re-verifies (plus ``signed_by``, the key id, and ``proof_checked``, what
    :func:`verify_proof` proved); otherwise CertificateError saying why. The gate's check and a
    campaign's (``minimum=False``: a campaign tests the claims, it does not enable a drive)."""
    cert = load(path)
    signer = verify_signature(cert, policy.keys, str(path))
    claims = cert["claims"]
    why = binding_refusals(claims, params, controller, Ts) if run is None else []
    why += refusals(claims, run=run, policy=policy, minimum=minimum)
    if why:
        raise CertificateError(f"{path}: " + "; ".join(why))
    try:
        proved = verify_proof(claims, params, controller)
    except CertificateError as exc:
        raise CertificateError(f"{path}: {exc}") from None
    return dict(claims, signed_by=signer, proof_checked=proved)


def check(path, run: RunConditions, policy: Policy) -> dict:
    """The claims of the certificate at ``path`` if it covers ``run`` under ``policy``
    (:func:`verify`, the gate's check)."""
    return verify(path, policy, run.params, run.controller, run.Ts, run=run)

"""The gate before the drive is enabled: a signed μ certificate must cover the run.

Certificates come from ``qcar certify --key`` (qcar.certificate): the drive is enabled only with
one signed by a key the rig trusts, whose claims cover this run exactly (rig, controller, Ts,
loop delay, safety options, mass, at least the rig's minimum uncertainty and friction model) and
whose proof re-verifies. Nonlinear evidence a certificate carries (a campaign verdict of the same controller on
the nonlinear rig, qcar.certificate.evidence) must be bound to it, and a rig whose RIG.gate.toml
says ``[require] nonlinear_evidence = true`` refuses a certificate without it. ``--no-gate`` skips the check for experiments; it is loud and recorded in
summary.json. :func:`decide` is the single place the session asks.

In a split run each side decides on its own: the controller announces the digest of the claims
it verified on the bus (Gate_Certificate), and a drive whose gate verified a certificate is not
enabled without that announcement (qcar.hil.plant_node); the drive then checks every command
against the certified law itself (velocity feedback: R times a reading it sent; a state-space
controller: the certified controller run on the readings it sent, qcar.hil.shadow).

A gate file that asks less than the default gate (``weaker_than_defaults = true`` in
RIG.gate.toml) is taken, and said at every run: :attr:`GateDecision.warnings`, in summary.json
and on stderr.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["GateError", "GateDecision", "decide", "NO_GATE_WARNING", "WEAK_GATE_WARNING"]

NO_GATE_WARNING = ("WARNING: --no-gate: the controller goes on the loop WITHOUT a μ certificate "
                   "check. For experiments only; recorded in summary.json.")


WEAK_GATE_WARNING = "WARNING: this rig's gate asks less than the default gate: "


class GateError(ValueError):
    """The gate refuses the run (message says why and what to do)."""


@dataclass(frozen=True)
class GateDecision:
    """What the gate decided, for the summary."""

    checked: bool
    no_gate: bool
    certificate: str | None
    note: str
    announce: bytes | None = None     # 8 bytes of the claims digest, sent / required on the bus
    gain: float | None = None         # certified velocity gain: the drive's law check (None: a
    #                                   state-space controller, which gets no law check)
    verified: tuple = ()              # what the gate checked, one line each
    law_controller: object = None     # the certified state-space controller: the drive runs it on
    #                                   the readings it sent and compares (qcar.hil.shadow)
    warnings: tuple = ()              # the gate policy's weakenings, one line each (said at every run)
    fmu: str | None = None            # an FMU controller's file: run uncertified (--no-gate only)

    def as_dict(self) -> dict:
        return {"checked": self.checked, "no_gate": self.no_gate,
                "certificate": self.certificate, "note": self.note,
                "announce": self.announce.hex() if self.announce else None,
                "verified": list(self.verified),
                "policy_warnings": [WEAK_GATE_WARNING + w for w in self.warnings]}


def decide(certificate: str | Path | None, no_gate: bool, run=None, rig_path=None,
           trust=()) -> GateDecision:
    """Allow or refuse the run (``run``: qcar.plant.run.RunConditions)."""
    fmu = _fmu_controller(run)
    if no_gate:
        if certificate is not None:
            raise GateError("--certificate and --no-gate exclude each other: give one")
        return GateDecision(False, True, None, "no certificate check (--no-gate)" +
                            (f"; {fmu}: an FMU controller, uncertified" if fmu else ""), fmu=fmu)
    if fmu:
        raise GateError(f"--controller {fmu}: an FMU controller is uncertified: qcar has no model of it to prove "
                        "robust stability, so no certificate covers it and the drive stays disabled; run it with "
                        "--no-gate (experiments only), or certify its linearisation as a state-space .toml")
    if certificate is None:
        raise GateError("qcar hil needs --certificate CERT.json (a signed μ certificate from "
                        "`qcar certify --key`) or --no-gate to run without the check")
    from qcar.certificate import CertificateError, Policy, check, claims_digest

    try:
        policy = Policy.for_rig(run.params, rig_path, trust)
    except CertificateError as exc:
        raise GateError(f"the gate's policy (--trust, RIG.gate.toml): {exc}") from None
    try:
        claims = check(certificate, run, policy)
    except CertificateError as exc:
        raise GateError(f"--certificate: {exc}") from None
    unc, res = claims["uncertainty"], claims["result"]
    verified = (f"signature: Ed25519, key {claims['signed_by']} (trusted: {policy.source}, "
                f"{len(policy.keys)} key(s))",
                f"rig parameters sha256 {claims['rig']['params_sha256']}",
                _controller_line(claims),
                f"safety {claims['safety']}",
                f"uncertainty m_C [{unc['mass_range'][0]:g}, {unc['mass_range'][1]:g}] kg, "
                f"param_unc {unc['param_unc']:g}, input_unc {unc['input_unc']:g}, friction "
                f"{unc.get('friction', 'none')} (rig minimum met, friction >= {policy.min_friction!r}: "
                f"{policy.source})",
                f"created {claims['created']}, valid until {claims.get('valid_until', '-')} (rig "
                f"maximum age {policy.max_age_days:g} days)",
                f"proof re-verified: the D-G scalings of {claims['proof_checked']['n_intervals']} "
                f"frequency intervals checked on the closed loop rebuilt from the claims (no "
                f"optimisation), covering the whole axis: μ <= {claims['proof_checked']['mu_upper']:.6g} < 1",
                _evidence_line(claims, policy))
    return GateDecision(True, False, str(certificate),
                        f"certified: mu upper peak {res['mu_upper_peak']:.4f} < 1 for m_C in "
                        f"[{unc['mass_range'][0]:g}, {unc['mass_range'][1]:g}] kg",
                        announce=claims_digest({k: v for k, v in claims.items()
                                                if k not in ("signed_by", "proof_checked")})[:8],
                        verified=verified, gain=claims["controller"].get("gain"),
                        law_controller=run.controller if claims["controller"]["kind"] == "statespace" else None,
                        warnings=policy.weakened)


def _evidence_line(claims, policy) -> str:
    """What the gate verified of the certificate's nonlinear evidence (or that it has none)."""
    ev = claims.get("evidence")
    required = "required" if policy.require_evidence else "not required"
    if ev is None:
        return f"nonlinear evidence: none ({required} by {policy.source})"
    good = ", ".join(f"{ev['verdicts'][k]} {k}" for k in ("settled", "decaying"))
    return (f"nonlinear evidence ({required} by {policy.source}): campaign {ev['campaign']['name']!r} "
            f"(digest {ev['campaign']['digest']}), {ev['runs']} runs ({ev['sampling']['corners']} corners and "
            f"{ev['sampling']['samples']} samples of the certified set, seed {ev['sampling']['seed']}, input "
            f"uncertainty {'sampled' if ev['sampling']['input'] else 'not sampled'}; "
            f"{len(ev['roads'])} roads, bumps up to {ev['max_bump_m']:g} m): {good}, no limit cycle; bound to "
            "this rig, controller, Ts and uncertainty")


def _fmu_controller(run) -> str | None:
    """The FMU of an FMU controller (a black box to the gate), else None."""
    from qcar.plant.controllers import FmuController

    ctrl = getattr(run, "controller", None)
    return ctrl.spec if isinstance(ctrl, FmuController) else None


def _controller_line(claims) -> str:
    """What the gate verified of the controller and the loop it was analysed on."""
    c, loop = claims["controller"], claims["loop"]
    if c["kind"] == "velocity":
        return (f"controller velocity:{c['gain']!r} (exact; the drive checks every command "
                f"against it); Ts {loop['Ts']!r} s, loop delay {loop['delay_Ts']} Ts (Padé)")
    return (f"controller {c['spec']} sha256 {c['sha256']} (exactly as loaded; the drive runs it "
            f"on the readings it sent and checks every command against it); Ts {loop['Ts']!r} s, sampled-data loop (ZOH, "
            f"{loop['compute_delay_samples']} sample of compute delay, no Padé loop delay)")

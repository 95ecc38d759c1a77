"""Producing a μ certificate (``qcar certify``): the robust-stability analysis the claims
describe, its proof, checked as the gate will check it, signed and written atomically.

Nothing is signed that no gate could load (the schema is checked on the signed certificate), nor a
controller whose design point is no trim of the rig; with a :class:`~qcar.certificate.policy.Policy`
nothing is analysed whose uncertainty that rig's gate refuses (the gate's own code decides)."""
from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

from qcar import uncertainty as U
from qcar.io.jsonvalues import finite_or_none
from qcar.plant.run import MAX_LIMIT_CYCLES, SafetyLimits

from .claims import (
    LOOP_DELAY,
    LOOP_MODELS,
    MAX_CERT_BYTES,
    SAMPLED_DATA_LOOP,
    CertificateError,
    as_controller,
    check_schema,
    controller_claims,
    design_point_mismatch,
    omega_range,
    rig_digest,
    sample_time_mismatch,
)
from .evidence import evidence_refusals
from .keys import sign
from .policy import Policy, uncertainty_refusals
from .proof import claims_plant, friction_proof_claims, proof_claims, verify_proof

__all__ = ["analyse", "certify", "save", "VALID_DAYS", "MAX_VALID_DAYS"]

VALID_DAYS = 365.0        # how long a certificate is valid by default (claims.valid_until)
MAX_VALID_DAYS = 36500.0


def analyse(p, controller, spec: U.UncertaintySpec, Ts: float, freqs: int) -> tuple[dict, dict | None]:
    """The robust-stability analysis the claims describe, over the uncertainty ``spec`` at sample
    time ``Ts``: (claims.result, claims.proof). The proof is robstab's cover of the whole frequency
    axis (unit circle) by intervals with their D-G scalings, and with the covered friction test its
    proof as ``proof.friction`` (the test's own run, signed as computed); None when μ is not below 1.
    CertificateError when μ < 1 only at the grid points (the cover did not close)."""
    ctrl = as_controller(controller)
    spec = _spec(spec).check(p)
    plant = claims_plant(p, ctrl, spec, Ts)
    if controller_claims(ctrl)["kind"] == "velocity":
        a = U.analyse(p, spec, ctrl.R, plant=plant, omega=U.continuous_omega(freqs), Ts=Ts,
                      pade_order=LOOP_DELAY["pade_order"])
    else:   # (the claims need the parameters' values only, not the dynamic atoms')
        a = U.analyse_controller(p, spec, ctrl, plant=plant, omega=U.discrete_omega(Ts, freqs), Ts=Ts,
                                 pade_order=SAMPLED_DATA_LOOP["physical_delay_pade_order"], dynamic_values=False)
    res = a.result
    result = {"mu_upper_peak": finite_or_none(a.mu_upper_peak), "mu_lower_peak": finite_or_none(a.mu_lower_peak),
              "critical_frequency": finite_or_none(a.critical_frequency),
              "robustly_stable": bool(a.robustly_stable)}
    if not a.robustly_stable:
        return result, None
    if res.coverage is None or res.guarantee != "whole frequency axis":
        raise CertificateError(f"μ upper peak {a.mu_upper_peak:.4g} < 1 holds at the {freqs} grid "
                               f"frequencies only (guarantee: {res.guarantee}); not certified: try "
                               "more --freqs")
    proof = proof_claims(res.coverage)
    test = a.friction_test
    if spec.friction_test == "zames-falb-covered" and test is not None and test.stable:
        proof["friction"] = friction_proof_claims(test)
    return result, proof


def _spec(uncertainty) -> U.UncertaintySpec:
    """An UncertaintySpec, or claims.uncertainty as one."""
    return uncertainty if isinstance(uncertainty, U.UncertaintySpec) else U.UncertaintySpec.from_claims(uncertainty)


def certify(p, rig_source: str, controller, uncertainty, Ts: float, freqs: int, safety, key,
            valid_days: float = VALID_DAYS, policy: Policy | None = None, evidence: dict | None = None) -> dict:
    """Run the analysis of ``controller`` (qcar.controllers.VelocityFeedback or
    DiscreteStateSpace; a bare number is a gain) over ``uncertainty`` (an UncertaintySpec, or
    its claims) under the ``safety`` limits (a qcar.plant.run.SafetyLimits, or their claims) and
    return the signed certificate (``key``: Ed25519 private key), valid for ``valid_days``.
    With ``policy`` (the rig's gate), an uncertainty that gate refuses is refused before the
    analysis runs (CertificateError naming the gate's setting). ``evidence`` (claims.evidence,
    from qcar.campaign.evidence) is attached and signed with the claims; evidence that is not
    about exactly this rig, controller, Ts and uncertainty, or holds a run that did not settle or
    decay, is refused before the analysis runs (the gate's own check)."""
    import qcar

    ctrl = as_controller(controller)
    ctrl_claims = controller_claims(ctrl)
    kind = ctrl_claims["kind"]
    for mismatch in (sample_time_mismatch(ctrl, Ts, "the analysis's Ts"), design_point_mismatch(ctrl, p)):
        if mismatch:
            raise CertificateError(mismatch)
    if not 0 < valid_days <= MAX_VALID_DAYS:
        raise CertificateError(f"valid_days {valid_days!r}: must be in (0, {MAX_VALID_DAYS:g}] days")
    spec = _spec(uncertainty).check(p)
    if policy is not None:
        why = uncertainty_refusals(spec.to_claims(), policy)
        if why:
            raise CertificateError("this rig's gate would refuse the certificate: " + "; ".join(why))
    now = datetime.now(timezone.utc).replace(microsecond=0)
    claims = {
        "tool": f"qcar {qcar.__version__}",
        "created": now.isoformat(),
        "valid_until": (now + timedelta(days=valid_days)).isoformat(),
        "rig": {"source": str(rig_source)[:256], "params_sha256": rig_digest(p)},
        "controller": ctrl_claims,
        "loop": {"Ts": float(Ts), **LOOP_MODELS[kind]},
        "uncertainty": spec.to_claims(),
        "analysis": {"freqs": int(freqs), "omega_range": omega_range(kind, float(Ts))},
        "safety": safety.claims(p) if isinstance(safety, SafetyLimits) else dict(safety),
    }
    _check_stop_ramp(claims["safety"]["ramp_rate_N_per_s"], p, float(Ts))
    if evidence is not None:
        claims["evidence"] = evidence
    why = evidence_refusals(claims, policy)     # (and, with a policy, whether that gate requires it)
    if why:
        raise CertificateError(("the nonlinear evidence is refused: " if evidence is not None else
                                "this rig's gate would refuse the certificate: ") + "; ".join(why))
    claims["result"], claims["proof"] = analyse(p, ctrl, spec, float(Ts), int(freqs))
    if claims["proof"] is not None:
        verify_proof(claims, p, ctrl)       # what the gate will check (no friction LMI), checked before signing
    cert = sign(claims, key)
    check_schema(json.loads(json.dumps(cert)), "the certificate to sign")   # as the gate will read it
    size = len(_text(cert).encode())
    if size > MAX_CERT_BYTES:
        raise CertificateError(f"the certificate would be {size} bytes, above the {MAX_CERT_BYTES} a gate "
                               "reads; nothing signed")
    return cert


def _check_stop_ramp(ramp: float, p, Ts: float) -> None:
    """qcar hil refuses a stop ramp from the force limit longer than MAX_LIMIT_CYCLES: a
    certificate of one could never be run."""
    cycles = p.actuator.force_max / (ramp * Ts)
    if not cycles <= MAX_LIMIT_CYCLES:
        raise CertificateError(f"--ramp-rate {ramp:g} N/s: the stop ramp from the force limit "
                               f"{p.actuator.force_max:g} N would take {cycles:.3g} cycles; qcar hil "
                               f"takes at most {MAX_LIMIT_CYCLES}, i.e. at least "
                               f"{p.actuator.force_max / (MAX_LIMIT_CYCLES * Ts):g} N/s")


def save(cert: dict, path) -> None:
    """Writes atomically: a half-written certificate never exists."""
    from qcar.io.outfiles import atomic_write

    with atomic_write(path, "--out") as fh:
        fh.write(_text(cert))


def _text(cert: dict) -> str:
    """The certificate's file as :func:`save` writes it."""
    return json.dumps(cert, indent=2) + "\n"

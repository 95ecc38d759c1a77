"""The proof a μ certificate carries, and its re-verification without trusting its producer.

The proof is robstab's cover of the whole frequency axis (the unit circle for a state-space
controller) by intervals, each with the D-G scalings that prove its μ bound (:func:`proof_claims`).
:func:`verify_proof` checks the stored scalings on the closed loop rebuilt from the claims by
``qcar.robust.check_certificate``, with no optimisation, so the gate trusts neither the
producer's numbers nor its optimiser. With ``--friction absstab`` the claims also carry the
friction's absolute-stability test as proved (``proof.friction``, :func:`friction_proof_claims`:
the Zames-Falb multiplier, its frequency condition's skew-mu cover and the friction loop's robstab
cover, each cover in the same encoding), checked by ``qcar.uncertainty.check_covered`` with no LMI
and no cover search.
"""
from __future__ import annotations

import base64

from qcar import uncertainty as U

from .claims import (
    FRICTION_PROOF_METHOD,
    LOOP_DELAY,
    PROOF_METHOD,
    SAMPLED_DATA_LOOP,
    CertificateError,
    claims_digest,
    controller_claims,
    controller_digest,
    proof_shapes,
    rig_digest,
)

__all__ = ["proof_claims", "proof_coverage", "friction_proof_claims", "friction_proof", "verify_proof", "claims_spec", "claims_plant", "claims_loop"]


def claims_spec(p, uncertainty: dict) -> U.UncertaintySpec:
    """claims.uncertainty as a qcar.uncertainty.UncertaintySpec, checked against the rig."""
    return U.UncertaintySpec.from_claims(uncertainty).check(p)


def claims_plant(p, ctrl, spec: U.UncertaintySpec, Ts: float = 1e-3):
    """The plant LFR the claims' analysis uses (with the outputs a state-space controller measures,
    for its sampled-data loop at Ts)."""
    if controller_claims(ctrl)["kind"] == "velocity":
        return U.plant_lfr(p, spec)
    return U.controller_plant(p, spec, ctrl, Ts=Ts)


def claims_loop(p, ctrl, uncertainty: dict, Ts: float):
    """The closed loop the claims describe, built as qcar.uncertainty.analyse /
    analyse_controller build it (certify checks the proof on it before signing, so the two
    cannot drift apart unnoticed). Velocity feedback: the paper's continuous loop with the 1.5 Ts
    Padé delay (LOOP_DELAY); a state-space controller: the sampled-data loop (SAMPLED_DATA_LOOP)."""
    spec = claims_spec(p, uncertainty)
    plant = claims_plant(p, ctrl, spec, Ts)
    if controller_claims(ctrl)["kind"] == "velocity":
        return U.rs_setup(p, plant, spec, ctrl.R, Ts=Ts, pade_order=LOOP_DELAY["pade_order"])
    return U.discrete_closed_loop(p, plant, spec, ctrl, Ts, SAMPLED_DATA_LOOP["physical_delay_pade_order"])


def proof_claims(coverage) -> dict:
    """claims.proof of a robstab cover (qcar.robust.mu.intervals.Coverage): its intervals'
    centres, radii, bounds and D-G scalings as raw little-endian arrays in base64. No pickle and
    no compression: the reader knows every array's byte count from n, rows and cols before it
    decodes one byte, and the values are exactly the ones the producer proved with."""
    import numpy as np

    ivs = coverage.intervals
    rows, cols = np.shape(ivs[0].D_l)[0], np.shape(ivs[0].D_r)[0]
    out = {"method": PROOF_METHOD, "mu_upper": float(coverage.upper), "dt": float(coverage.dt),
           "n_intervals": len(ivs), "rows": int(rows), "cols": int(cols)}
    for name, (dtype, shape) in proof_shapes(len(ivs), rows, cols).items():
        a = np.array([getattr(iv, name) for iv in ivs], dtype=dtype).reshape(shape)
        out[name] = base64.b64encode(a.tobytes()).decode("ascii")
    return out


def proof_coverage(proof, where: str = "claims.proof", **fields):
    """The Coverage that claims.proof (or the cover at ``where``) describes, its schema checked,
    every number finite (omega may be +inf: the tail interval); ``fields``: the Coverage's other
    fields (a skew cover's ``fixed`` and ``skew``)."""
    import numpy as np

    from qcar.robust.mu.intervals import Coverage, Interval

    a = {}
    for name, (dtype, shape) in proof_shapes(proof["n_intervals"], proof["rows"], proof["cols"]).items():
        try:
            raw = base64.b64decode(proof[name], validate=True)
            a[name] = np.frombuffer(raw, dtype=dtype).reshape(shape)
        except ValueError:
            raise CertificateError(f"{where}.{name}: not base64 of {dtype} {shape}") from None
        finite = np.isfinite(a[name]) | ((a[name] == np.inf) if name == "omega" else False)
        if not finite.all():
            raise CertificateError(f"{where}.{name}: holds a value that is not a finite number")
    intervals = [Interval(float(w), float(r), float(b), Dl, Dr, G) for w, r, b, Dl, Dr, G in
                 zip(a["omega"], a["radius"], a["beta"], a["D_l"], a["D_r"], a["G"])]
    return Coverage(upper=float(proof["mu_upper"]), intervals=intervals, dt=float(proof["dt"]), **fields)


def friction_proof_claims(test) -> dict:
    """claims.proof.friction of a proved covered friction test (qcar.uncertainty.friction_cover's
    CoveredTest): the multiplier, the frequency condition's cover (its level g and fixed blocks)
    and the friction loop's robstab cover (its margin), the covers as :func:`proof_claims`."""
    M, cov, st = test.multiplier, test.fdi.coverage, test.stability
    return {"method": FRICTION_PROOF_METHOD,
            "multiplier": {"m0": float(M.m0), "causal": [float(c) for c in M.causal],
                           "anticausal": [float(c) for c in M.anticausal]},
            "frequency_condition": {**proof_claims(cov), "level": float(cov.skew),
                                    "fixed": [bool(x) for x in cov.fixed]},
            "stability": {**proof_claims(st.coverage), "margin": float(st.lower)}}


def friction_proof(fp) -> tuple:
    """(multiplier, frequency-condition cover, robstab result) of claims.proof.friction, as
    qcar.uncertainty.check_covered takes them."""
    from types import SimpleNamespace

    import numpy as np

    from qcar.robust.absstab import Multiplier

    where = "claims.proof.friction"
    m = fp["multiplier"]
    M = Multiplier(float(m["m0"]), np.array(m["causal"], float), np.array(m["anticausal"], float))
    fc = fp["frequency_condition"]
    fdi = proof_coverage(fc, f"{where}.frequency_condition", fixed=tuple(fc["fixed"]), skew=float(fc["level"]))
    st = fp["stability"]
    stability = SimpleNamespace(coverage=proof_coverage(st, f"{where}.stability"), lower=float(st["margin"]))
    return M, fdi, stability


_VERIFIED: dict[bytes, dict] = {}   # what was verified -> its outcome, for this process


def verify_proof(claims: dict, params, controller=None) -> dict:
    """Re-verify the claimed proof without trusting its producer; returns what it proves
    (``mu_upper``: the largest interval bound, ``n_intervals``) or raises CertificateError.

    The stored intervals and D-G scalings are checked on the closed loop rebuilt from the claims
    (:func:`qcar.robust.check_proof`: a matrix inequality and a few norms per interval, no
    optimisation): each interval's scalings prove its bound, the intervals cover the whole
    frequency axis (the unit circle for a state-space controller), and the claimed μ peak is no
    smaller than the largest bound proved. The claims name a state-space controller by its digest
    only, so ``controller`` (the one that will run) must be given for that kind and match it.
    The friction model's checks follow (qcar.uncertainty.friction_problems): a stored
    ``proof.friction`` is checked on the friction loop rebuilt from the rig and the claims; a
    certificate without one (a gridded test, or a covered one without the entry) has its test
    run again.
    """
    from types import SimpleNamespace

    from qcar.plant.controllers import DiscreteStateSpace, VelocityFeedback
    from qcar.robust import check_proof

    cc = claims["controller"]
    if cc["kind"] == "velocity":
        controller = VelocityFeedback(cc["gain"])
    elif not (isinstance(controller, DiscreteStateSpace)
              and controller_digest(controller) == cc["sha256"]):
        raise CertificateError(f"the proof about {cc['spec']!r} can only be checked with the "
                               f"controller whose sha256 is {cc['sha256']}")
    claimed = claims["result"]["mu_upper_peak"]
    if claims.get("proof") is None or claimed is None:
        raise CertificateError("the certificate carries no proof (μ is not claimed below 1)")
    key = claims_digest({"claims": claims, "rig": rig_digest(params)})
    if key in _VERIFIED:
        return _VERIFIED[key]
    loop = claims_loop(params, controller, claims["uncertainty"], claims["loop"]["Ts"])
    chk = check_proof(SimpleNamespace(coverage=proof_coverage(claims["proof"]), lower=None), loop)
    if not chk.ok:
        more = f" (and {len(chk.problems) - 1} more)" if len(chk.problems) > 1 else ""
        raise CertificateError(f"the stored proof does not hold for this rig and controller: "
                               f"{chk.problems[0]}{more}")
    if chk.upper >= 1.0:
        raise CertificateError(f"the stored proof proves μ <= {chk.upper:.6g} only (>= 1): not proved")
    if chk.upper > claimed * (1 + 1e-9):
        raise CertificateError(f"the stored proof proves μ <= {chk.upper:.6g}, above the claimed "
                               f"{claimed}: the claims do not hold")
    # the friction model's other checks: the stuck strut re-done, and the absolute-stability test's
    # stored proof checked (no LMI), or, for a certificate without one, the test run again
    stored = claims["proof"].get("friction")
    problems = U.friction_problems(params, claims_spec(params, claims["uncertainty"]), controller,
                                   None if stored is None else friction_proof(stored), Ts=float(claims["loop"]["Ts"]))
    if problems:
        raise CertificateError(f"{problems[0]}: not proved")
    _VERIFIED[key] = {"mu_upper": chk.upper, "n_intervals": chk.n_intervals}
    return _VERIFIED[key]

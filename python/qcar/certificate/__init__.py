"""μ certificates: the signed file that lets a controller on the loop (the HIL gate).

    claims   what a certificate claims, its format and schema, bounded reads (``load``)
    keys     Ed25519 key pairs, signing, signature checks
    proof    the stored proof (intervals and D-G scalings) and its re-verification
    produce  ``qcar certify``: the analysis the claims describe, proved, signed, saved
    policy   what a rig's gate demands (trusted keys, minimum uncertainty, maximum age, required
             evidence), ``refusals``, ``verify`` (the gate's and a campaign's check) and ``check``
    evidence the nonlinear evidence a certificate may carry (a campaign verdict) and its checks

"Certificate" means the signed file only; the μ bounds' own evidence is its *proof*.
"""
from qcar.plant.run import RunConditions, SafetyLimits

from .claims import (
                     EVIDENCE_METHOD,
                     FORMAT,
                     LOOP_DELAY,
                     LOOP_MODELS,
                     MAX_CERT_BYTES,
                     MAX_FREQS,
                     MAX_KEY_BYTES,
                     OMEGA_RANGE,
                     SAMPLED_DATA_LOOP,
                     VERDICTS,
                     CertificateError,
                     claims_digest,
                     controller_claims,
                     controller_digest,
                     load,
                     omega_range,
                     rig_digest,
)
from .evidence import evidence_refusals
from .keys import key_id, keygen, load_private_key, load_public_key, load_public_keys, sign
from .policy import Policy, check, refusals, verify
from .produce import MAX_VALID_DAYS, VALID_DAYS, analyse, certify, save
from .proof import proof_claims, verify_proof

__all__ = ["CertificateError", "FORMAT", "MAX_CERT_BYTES", "MAX_KEY_BYTES", "MAX_FREQS", "LOOP_DELAY",
           "SAMPLED_DATA_LOOP", "LOOP_MODELS", "OMEGA_RANGE", "Policy", "RunConditions", "SafetyLimits", "rig_digest",
           "claims_digest", "analyse", "certify", "sign", "save", "load", "check", "verify_proof", "keygen",
           "load_public_key", "load_private_key", "key_id", "controller_digest", "controller_claims", "omega_range",
           "proof_claims", "refusals", "load_public_keys", "VALID_DAYS", "MAX_VALID_DAYS", "verify",
           "evidence_refusals", "EVIDENCE_METHOD", "VERDICTS"]

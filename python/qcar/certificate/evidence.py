"""Nonlinear evidence in a certificate (``claims.evidence``): a campaign's verdict of the same
controller on the nonlinear rig, signed with the rest of the claims.

The μ proof is about the linearised loop; the evidence says what the nonlinear rig (stick-slip
friction, saturations, lift-off) did with the same controller over the same uncertain set: the
corners and random samples of the certified mass range and strut band (qcar.campaign), the roads
run (each with its peak height), and the run verdict of every run (the C++ verdict: settled,
decaying, limit cycle, growing, diverged). It is evidence, not proof: runs on samples.

The producer (qcar.campaign.evidence) writes it, its schema is claims' (check_evidence_schema);
:func:`evidence_refusals` is what ``qcar certify``
asks before signing and what the gate asks before the drive is enabled: the evidence must be
about the certificate's rig, controller, sample time and uncertainty exactly, hold no run that did
not settle or decay, count consistently, and meet the rig's ``[require]`` settings. Its signature
is the certificate's (an edited evidence block fails it).
"""
from __future__ import annotations

from .claims import BAD_VERDICTS, EVIDENCE_METHOD, GOOD_VERDICTS, VERDICTS, check_evidence_schema

__all__ = ["EVIDENCE_METHOD", "GOOD_VERDICTS", "BAD_VERDICTS", "VERDICTS", "check_evidence_schema",
           "evidence_refusals"]

def _same_controller(a: dict, b: dict) -> bool:
    key = "gain" if a["kind"] == "velocity" else "sha256"
    return a["kind"] == b["kind"] and a.get(key) == b.get(key)


def _binding(ev: dict, c: dict) -> list[str]:
    """Why the evidence is not about the certificate's rig, controller, Ts and uncertainty."""
    why = []
    if ev["rig"]["params_sha256"] != c["rig"]["params_sha256"]:
        why.append("the nonlinear evidence is of another rig (claims.evidence.rig.params_sha256 differs from "
                   "claims.rig's): not evidence for this certificate")
    if not _same_controller(ev["controller"], c["controller"]):
        why.append(f"the nonlinear evidence is of another controller ({ev['controller']['spec']!r}, the "
                   f"certificate's is {c['controller']['spec']!r}): not evidence for this certificate")
    if ev["run"]["Ts"] != c["loop"]["Ts"]:
        why.append(f"the nonlinear evidence ran at Ts = {ev['run']['Ts']!r} s, the certificate's loop has "
                   f"Ts = {c['loop']['Ts']!r} s")
    eu, cu = ev["uncertainty"], c["uncertainty"]
    if [float(m) for m in eu["mass_range"]] != [float(m) for m in cu["mass_range"]]:
        why.append(f"the nonlinear evidence samples m_C in [{eu['mass_range'][0]:g}, {eu['mass_range'][1]:g}] kg, "
                   f"the certificate claims [{cu['mass_range'][0]:g}, {cu['mass_range'][1]:g}] kg: its samples "
                   "and corners are not those of the certified set")
    for k in ("param_unc", "input_unc", "lfr"):
        if eu[k] != cu[k]:
            why.append(f"the nonlinear evidence's {k} = {eu[k]!r}, the certificate's {cu[k]!r}: its samples "
                       "are not those of the certified set")
    return why


def _verdict(ev: dict) -> list[str]:
    """Why the evidence's runs are no evidence of stability, or do not add up."""
    why = []
    counts, runs = ev["verdicts"], ev["runs"]
    if sum(counts.values()) != runs:
        why.append(f"the nonlinear evidence's verdicts add up to {sum(counts.values())}, not its {runs} runs")
    cases = (ev["sampling"]["samples"] + ev["sampling"]["corners"]) * len(ev["roads"])
    if cases != runs:
        why.append(f"the nonlinear evidence claims {runs} runs, its samples x roads are {cases}")
    if ev["sampling"]["corners"] == 0:
        why.append("the nonlinear evidence ran no corner of the certified set")
    bad = {k: counts[k] for k in BAD_VERDICTS if counts[k]}
    if bad:
        said = ", ".join(f"{n} {k}" for k, n in bad.items())
        why.append(f"the nonlinear evidence holds runs that did not settle or decay ({said} of {runs} runs): "
                   "the nonlinear rig is not stable with this controller on the certified set")
    return why


def _requirements(ev: dict | None, policy) -> list[str]:
    """Why the evidence (None: there is none) falls short of the rig's [require] settings."""
    if not policy.require_evidence:
        return []
    if ev is None:
        return [f"carries no nonlinear evidence (claims.evidence); this rig requires it "
                f"({policy.setting('require', 'nonlinear_evidence')}): certify it with --evidence CAMPAIGN_DIR"]
    why = []
    if ev["runs"] < policy.min_evidence_runs:
        why.append(f"the nonlinear evidence has {ev['runs']} runs; this rig requires at least "
                   f"{policy.min_evidence_runs} ({policy.setting('require', 'min_runs')})")
    if ev["max_bump_m"] < policy.min_evidence_bump_m:
        why.append(f"the nonlinear evidence's largest bump is {ev['max_bump_m']:g} m; this rig requires roads up "
                   f"to at least {policy.min_evidence_bump_m:g} m ({policy.setting('require', 'max_bump_m')})")
    return why


def evidence_refusals(c: dict, policy=None) -> list[str]:
    """Why the gate refuses the nonlinear evidence of schema-checked claims ``c`` (empty: it does not).
    Evidence that is there is always checked; ``policy`` (a qcar.certificate.policy.Policy; None:
    none) adds the rig's [require] settings."""
    ev = c.get("evidence")
    why = [] if ev is None else _binding(ev, c) + _verdict(ev)
    return why + ([] if policy is None else _requirements(ev, policy))

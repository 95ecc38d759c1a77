"""The Monte Carlo verdict of a campaign against a μ certificate.

The certificate is verified first, as the HIL gate verifies it (qcar.campaign.spec.verify_certificate:
signature, proof, rig, controller, Ts, dates). A case is inside the certified set when it runs the
certificate's controller on the certificate's rig, at a mass inside its range and with strut rates inside its uncertainty
(|c_C0 / c_bar - 1| <= eta, likewise d_C0). The certificate claims every such case is stable;
the verdict counts how many are, and lists every one that is not.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from qcar.campaign.spec import Campaign, certificate_facts, certified_controller, verify_certificate

__all__ = ["verdict", "UNSTABLE_FIELDS"]

UNSTABLE_FIELDS = ("case_id", "controller", "m_C", "c_C0", "d_C0", "road", "ended", "reason", "max_abs_F_act",
                   "verdict", "decay_rate", "cycle_amplitude", "cycle_force", "cycle_frequency")
_TOL = 1e-9


def _inside(cols: dict, cert: dict) -> np.ndarray:
    spec = cert["controller"]
    lo, hi = cert["mass_range"]
    eta = cert["param_unc"]
    m = cols["m_C"]
    ok = (cols["controller"] == spec) & (m >= lo - _TOL * hi) & (m <= hi + _TOL * hi)
    for rate, bar in (("c_C0", "c_bar"), ("d_C0", "d_bar")):
        ok &= np.abs(cols[rate] / cols[bar] - 1.0) <= eta + _TOL
    if "input_gain" in cols:       # (results of a campaign that sampled the input uncertainty)
        ok &= np.abs(cols["input_gain"] - 1.0) <= cert["input_unc"] + _TOL
    return ok


def verdict(table, meta: dict, certificate=None, trust=()) -> dict:
    """Counts of the results ``table`` (pyarrow) of the campaign ``meta`` (campaign.json),
    against ``certificate`` (a path; default the campaign's own), verified with the keys ``trust``."""
    cols = {k: np.asarray(table[k].to_numpy(zero_copy_only=False)) for k in table.column_names}
    camp = Campaign(**{k: tuple(v) if isinstance(v, list) else v for k, v in meta["campaign"].items()})
    stable = cols["stable"].astype(bool)
    out = {"campaign": camp.name, "cases": int(len(stable)), "expected_cases": int(meta["chunks"] *
                                                                                     meta["cases_per_chunk"]),
           "stable": int(stable.sum()), "samples": int(meta["chunks"]),
           "corners": int(np.unique(cols["chunk"][cols["corner"].astype(bool)]).size),
           "controllers": {}}
    for c in camp.controllers:
        sel = cols["controller"] == c
        out["controllers"][c] = {"cases": int(sel.sum()), "stable": int(stable[sel].sum()),
                                 "max_abs_F_act": float(np.max(cols["max_abs_F_act"][sel], initial=0.0)),
                                 "rms_acc_max": float(np.max(cols["rms_acc"][sel], initial=0.0))}
    path = certificate or camp.certificate
    if not path:
        return out
    claims = verify_certificate(dataclasses.replace(camp, certificate=str(path)), trust)
    cert = certificate_facts(path)
    cert["controller"] = certified_controller(claims["controller"], camp, f"certificate {path}: it certifies").spec   # as the rows name it
    inside = _inside(cols, cert)
    bad = inside & ~stable
    out["certificate"] = {k: cert[k] for k in ("path", "controller", "mass_range", "param_unc", "input_unc", "lfr",
                                               "mu_upper_peak", "robustly_stable")}
    out["inside"] = {"cases": int(inside.sum()), "stable": int((inside & stable).sum())}
    out["outside"] = {"cases": int((~inside).sum()), "stable": int((~inside & stable).sum())}
    out["unstable_inside"] = [{k: _plain(cols[k][i]) for k in UNSTABLE_FIELDS} for i in np.flatnonzero(bad)]
    return out


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v

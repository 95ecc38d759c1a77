"""A campaign's results as a certificate's nonlinear evidence (``claims.evidence``,
qcar.certificate.evidence): what ran (the campaign's digest, its rig, the controller, the uncertain
set it sampled (mass range, strut band and, if the campaign sampled it, the input uncertainty), the seed, the roads with their peak heights, the run options), how many runs, and
the run verdict of each, counted.

The results are read through qcar.campaign.results (every chunk's digest checked) and must be
complete. What the evidence must match to be signed -- the certificate's rig, controller, Ts and
uncertainty, no run that did not settle or decay -- is decided by the gate's own code when
``qcar certify`` attaches it (qcar.certificate.evidence.evidence_refusals), not here.
"""
from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa

from qcar.campaign.results import campaign_of, read_campaign, read_results
from qcar.campaign.spec import CampaignError, build_roads, certified_controller

__all__ = ["evidence_claims"]


def evidence_claims(out, controller) -> dict:
    """claims.evidence of the finished campaign in the results directory ``out`` for
    ``controller`` (the one to certify; it must be one of the campaign's). CampaignError (one
    line) for an unfinished campaign, one without a run verdict, or of another controller."""
    from qcar.certificate import EVIDENCE_METHOD, VERDICTS, controller_claims, rig_digest

    out = Path(out)
    meta = read_campaign(out)
    camp = campaign_of(meta, str(out / "campaign.json"))
    cc = controller_claims(controller)
    ctrl = certified_controller(cc, camp, f"{out}: the controller to certify,")
    if camp.settle == 0:
        raise CampaignError(f"{out}: the campaign ran no quiet road ([run] settle = 0): its runs have no verdict")
    table = read_results(out)
    rows = table.filter(pa.array(np.asarray(table["controller"].to_numpy(zero_copy_only=False)) == ctrl.spec))
    roads = build_roads(camp)
    expected = meta["chunks"] * len(roads)
    if rows.num_rows != expected:
        raise CampaignError(f"{out}: {rows.num_rows} of the {expected} runs of {ctrl.spec} are finished; "
                            "`qcar campaign run ... --resume` finishes the campaign")
    counts = Counter(str(v) for v in rows["verdict"].to_pylist())
    unknown = set(counts) - set(VERDICTS)
    if unknown:
        raise CampaignError(f"{out}: run verdicts {sorted(unknown)} are none of {list(VERDICTS)}")
    corner = np.asarray(rows["corner"].to_numpy(zero_copy_only=False), dtype=bool)
    corners = int(np.unique(np.asarray(rows["chunk"].to_numpy())[corner]).size)
    road_claims = [{"spec": spec, "seed": seed, "peak_m": float(np.max(np.abs(r.z)))} for spec, seed, r in roads]
    bumps = [r["peak_m"] for r in road_claims if r["spec"].startswith("bump:")]
    return {
        "method": EVIDENCE_METHOD,
        "campaign": {"name": camp.name[:256], "digest": meta["digest"], "results_sha256": _digest(meta, rows)},
        "rig": {"params_sha256": rig_digest(camp.params())},
        "controller": controller_claims(ctrl),
        "uncertainty": {"mass_range": [float(m) for m in camp.mass_range], "param_unc": float(camp.param_unc),
                        "input_unc": float(camp.input_unc), "lfr": camp.lfr},
        "sampling": {"samples": int(meta["chunks"]) - corners, "corners": corners, "seed": int(camp.seed),
                     "input": bool(camp.sample_input and camp.input_unc > 0)},
        "roads": road_claims,
        "max_bump_m": max(bumps, default=0.0),
        "run": {"duration": float(camp.duration), "settle": float(camp.settle), "Ts": float(camp.Ts),
                "dt": float(camp.dt), "solver": camp.solver},
        "runs": int(rows.num_rows),
        "verdicts": {k: int(counts.get(k, 0)) for k in VERDICTS},
    }


def _digest(meta: dict, rows) -> str:
    """SHA-256 of campaign.json's own digest and the counted rows (traces the evidence to its files)."""
    h = hashlib.sha256(meta["file_sha256"].encode())
    h.update(json.dumps(rows.to_pydict(), sort_keys=True).encode())
    return h.hexdigest()

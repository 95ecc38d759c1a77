"""``qcar mu --scheduler``: the μ analysis of a mass range split into sub-ranges, one Dask task each.

The closed loop is robustly stable over [lo, hi] exactly when it is over every sub-range (the
uncertainty set is their union), so the verdict is the conjunction; each sub-range gets its own
trim-point LFR (fitted over the sub-range). μ values are relative to each sub-range's own
δ_TP scale, so the peak reported is the largest sub-range's, not the whole range's μ.
"""
from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_arguments", "split_ranges", "run_split"]


def add_arguments(parser) -> None:
    parser.add_argument("--scheduler", metavar="WHERE", help="split the mass range over Dask workers: 'local' "
                                                             "(LocalCluster on 127.0.0.1) or tcp://HOST:8786")
    parser.add_argument("--split", type=int, default=None, metavar="N",
                        help="with --scheduler: N equal mass sub-ranges (default: the number of workers)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes of --scheduler local (2)")


def split_ranges(lo: float, hi: float, n: int) -> list[tuple[float, float]]:
    edges = [lo + (hi - lo) * k / n for k in range(n + 1)]
    edges[-1] = hi
    return list(zip(edges[:-1], edges[1:]))


def _analyse(args, p, R, m_range):
    from qcar.mu_cli import analyse_gain

    sub = argparse.Namespace(**{**vars(args), "mass": f"{m_range[0]!r}:{m_range[1]!r}"})
    return analyse_gain(sub, p, R, quiet=True)[0]


def run_split(args, p, R) -> int:
    from qcar.campaign import CampaignError, connect
    from qcar.mu_cli import parse_range

    if args.plot:
        raise CampaignError("--plot needs the whole range in one analysis; drop --scheduler to plot")
    n = args.split or args.workers
    if not (isinstance(n, int) and 1 <= n <= 64):
        raise CampaignError(f"--split {n!r}: need 1..64 sub-ranges")
    ranges = split_ranges(*parse_range(args.mass, p), n)
    with connect(args.scheduler, args.workers) as client:
        if not args.json:
            print(f"qcar mu: {n} mass sub-ranges on Dask ({client.dashboard_link})", file=sys.stderr, flush=True)
        subs = client.gather([client.submit(_analyse, args, p, R, r, pure=False) for r in ranges])
    worst = max(subs, key=lambda s: float("inf") if s["mu_upper_peak"] is None else s["mu_upper_peak"])
    out = {"gain": R, "mass_range": [ranges[0][0], ranges[-1][1]], "robustly_stable": all(s["robustly_stable"]
                                                                                           for s in subs),
           "mu_upper_peak": worst["mu_upper_peak"], "worst_sub_range": worst["mass_range"], "worst": worst["worst"],
           "sub_ranges": subs}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    verdict = "robustly stable" if out["robustly_stable"] else "NOT robustly stable"
    print(f"R = {R:g} N s/m, m_C in [{out['mass_range'][0]:g}, {out['mass_range'][1]:g}] kg in {n} sub-ranges, "
          f"{args.lfr} LFR -> {verdict}")
    for s in subs:
        mu = "inf" if s["mu_upper_peak"] is None else f"{s['mu_upper_peak']:.4f}"
        low = "inf" if s["mu_lower_peak"] is None else f"{s['mu_lower_peak']:.4f}"
        print(f"  [{s['mass_range'][0]:7.2f}, {s['mass_range'][1]:7.2f}] kg: mu upper {mu}, lower {low} -> "
              f"{'RS' if s['robustly_stable'] else 'not RS'}")
    return 0

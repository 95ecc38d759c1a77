"""``qcar campaign``: Monte Carlo campaigns on Dask, their verdict, and the stability map.

    qcar campaign run CAMPAIGN.toml --out RESULTS [--certificate CERT.json --trust KEY.pub]
                      [--scheduler local|tcp://HOST:8786] [--workers 2] [--resume]
    qcar campaign report RESULTS [--certificate CERT.json] [--trust KEY.pub] [--json]

A certificate is verified as the HIL gate verifies it (signature by a trusted key: --trust or the
rig's RIG.gate.toml; its proof; rig, controller and Ts; dates) before any run or verdict.
    qcar campaign map --out MAP.png [--mass 45:125:10] [--mu-ranges 45:65,65:85,...] [--scheduler ...]
"""
from __future__ import annotations

import json
import sys

from qcar.cli import options
from qcar.cli.main import UsageError

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="campaign_command", metavar="ACTION", required=True)
    r = sub.add_parser("run", allow_abbrev=False, help="run (or --resume) a campaign described by a TOML file")
    r.add_argument("campaign", metavar="CAMPAIGN.toml", help="campaign file (see docs/campaigns.md)")
    r.add_argument("--out", required=True, metavar="DIR", help="results directory (Parquet per chunk)")
    r.add_argument("--certificate", metavar="CERT", help="certificate JSON (instead of the file's): its controller, "
                                                         "mass range and uncertainty model")
    _add_trust(r)
    r.add_argument("--resume", action="store_true", help="finish the chunks missing in --out")
    _add_scheduler(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(campaign_func=cmd_run)

    p = sub.add_parser("report", allow_abbrev=False, help="the verdict of a campaign against its certificate")
    p.add_argument("results", metavar="RESULTS", help="results directory of qcar campaign run")
    p.add_argument("--certificate", metavar="CERT", help="certificate JSON (default: the campaign's own)")
    _add_trust(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(campaign_func=cmd_report)

    m = sub.add_parser("map", allow_abbrev=False, help="stability map: nonlinear limit of R over m_C beside "
                                                       "the mu boundary")
    m.add_argument("--out", required=True, metavar="PNG", help="figure to write (the data go beside it as .json)")
    m.add_argument("--mass", default="45:125:10", metavar="KG", help="masses for the nonlinear limit (45:125:10)")
    m.add_argument("--mu-ranges", default="45:65,65:85,85:105,105:125", metavar="LO:HI,...",
                   help="mass sub-ranges for the mu boundary ('' for none; 45:65,65:85,85:105,105:125)")
    m.add_argument("--param-unc", type=float, default=0.0, metavar="ETA", help="mu: strut uncertainty (0)")
    m.add_argument("--input-unc", type=float, default=0.05, metavar="LEVEL", help="mu: input uncertainty (0.05)")
    m.add_argument("--freqs", type=int, default=60, metavar="N", help="mu: frequencies per analysis (60)")
    m.add_argument("--road", default="bump:0.05:0.5", metavar="SPEC", help="test road (bump:0.05:0.5)")
    m.add_argument("--duration", type=float, default=3.0, metavar="S", help="test run before the quiet road (3)")
    m.add_argument("--R-far", type=float, default=-20000.0, metavar="R", help="bisection bracket end (-20000)")
    m.add_argument("--tol", type=float, default=100.0, metavar="R", help="nonlinear bisection tolerance (100)")
    m.add_argument("--mu-tol", type=float, default=500.0, metavar="R", help="mu bisection tolerance (500)")
    options.add_rig(m)
    _add_scheduler(m)
    m.add_argument("--quiet", action="store_true", help="no progress bar")
    m.set_defaults(campaign_func=cmd_map)


def _add_trust(parser) -> None:
    parser.add_argument("--trust", action="append", default=[], metavar="KEY.pub",
                        help="public key(s) the certificate may be signed by (repeatable; besides the trusted_keys "
                             "of the rig's RIG.gate.toml)")


def _add_scheduler(parser) -> None:
    parser.add_argument("--scheduler", default="local", metavar="WHERE",
                        help="'local' (a LocalCluster of worker processes on 127.0.0.1) or tcp://HOST:8786 (local)")
    parser.add_argument("--workers", type=int, default=2, metavar="N", help="worker processes of --scheduler local (2)")


def run(args) -> int:
    return args.campaign_func(args)


def cmd_run(args) -> int:
    from qcar import campaign
    from qcar.cli.main import EXIT_CHECK_FAILED, EXIT_INTERRUPTED

    camp = campaign.load(args.campaign, certificate=args.certificate, trust=args.trust)
    try:
        res = campaign.run(camp, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                           progress=not args.quiet, trust=args.trust)
    except campaign.CampaignIncomplete as e:
        again = " ".join(["qcar campaign run", args.campaign, "--out", args.out] +
                         (["--certificate", args.certificate] if args.certificate else []) +
                         [a for k in args.trust for a in ("--trust", k)] +
                         ([] if args.scheduler == "local" else ["--scheduler", args.scheduler]) + ["--resume"])
        print(f"qcar campaign: {e.why}; {e.saved} of {e.total} chunks saved in {args.out}; `{again}` continues",
              file=sys.stderr)
        return EXIT_INTERRUPTED if e.interrupted else EXIT_CHECK_FAILED
    print(f"qcar campaign {camp.name}: {res['cases']} cases in {res['chunks']} chunks; ran {res['chunks_run']} "
          f"(found {res['chunks_before']} done) in {res['seconds']:.1f} s; results in {args.out}")
    return 0


def cmd_report(args) -> int:
    from qcar import campaign
    from qcar.campaign.verdict import verdict

    v = verdict(campaign.read_results(args.results), campaign.read_campaign(args.results), args.certificate,
                trust=args.trust)
    if args.json:
        print(json.dumps(v, indent=2))
    else:
        print("\n".join(_verdict_lines(v)))
    return 0


def _verdict_lines(v: dict) -> list[str]:
    from qcar.plant.simulation import run_verdict

    lines = [f"campaign {v['campaign']}: {v['cases']} of {v['expected_cases']} cases finished "
             f"({v['samples']} samples of the uncertain model, {v['corners']} of them corners); "
             f"{v['stable']} stable"]
    lines.append(f"  {'controller':<22} {'cases':>7} {'stable':>7} {'max |F_act| [N]':>16} {'max RMS acc [m/s^2]':>20}")
    for c, r in v["controllers"].items():
        lines.append(f"  {c:<22} {r['cases']:>7} {r['stable']:>7} {r['max_abs_F_act']:>16.0f} {r['rms_acc_max']:>20.3f}")
    cert = v.get("certificate")
    if cert is None:
        lines.append("no certificate: give --certificate CERT.json for the verdict")
        return lines
    mu = cert["mu_upper_peak"]
    claim = "robustly stable (signature and proof verified)"   # (verdict() refuses any other certificate)
    lines.append(f"certificate {cert['path']}: {cert['controller']} on m_C in [{cert['mass_range'][0]:g}, "
                 f"{cert['mass_range'][1]:g}] kg, strut ±{100 * cert['param_unc']:g} %, input uncertainty "
                 f"{cert['input_unc']:g}: mu upper peak {mu if mu is None else f'{mu:.4f}'} -> {claim}")
    ins, outs = v["inside"], v["outside"]
    lines.append(f"verdict: {ins['stable']} of {ins['cases']} cases stable inside the certified set"
                 f" ({outs['stable']} of {outs['cases']} outside it)")
    for r in v["unstable_inside"]:
        lines.append(f"  UNSTABLE case {r['case_id']}: {r['controller']}, m_C = {r['m_C']:.2f} kg, c_C0 = "
                     f"{r['c_C0']:.0f} N/m, d_C0 = {r['d_C0']:.0f} N s/m, {r['road']}: {run_verdict(r)}"
                     f"{' ' + r['reason'] if r['reason'] else ''}")
    return lines


def cmd_map(args) -> int:
    import qcar
    from qcar.campaign import connect
    from qcar.campaign.stability import plot_map, stability_map
    from qcar.io.outfiles import atomic_write, check_output
    from qcar.plant.simulation import run_verdict

    p = options.load_rig(args.rig)
    masses = options.masses(args.mass)
    ranges = [options.mass_range(r, p) for r in args.mu_ranges.split(",") if r.strip()]
    if not (-1e6 < args.R_far < 0 and 0 < args.tol and 0 < args.mu_tol):
        raise UsageError(f"--R-far {args.R_far:g} must be in (-1e6, 0) and --tol/--mu-tol > 0")
    options.level("--param-unc", args.param_unc)
    options.level("--input-unc", args.input_unc)
    out = check_output(args.out, "--out")           # both files checked before the work, not after
    check_output(out.with_suffix(".json"), "--out")
    road = qcar.roads.parse_road_spec(args.road, duration=args.duration)
    with connect(args.scheduler, args.workers) as client:
        if not args.quiet:
            print(f"qcar campaign map: Dask dashboard {client.dashboard_link}", file=sys.stderr, flush=True)
        data = stability_map(client, p, masses, ranges, road, args.duration, args.param_unc, args.input_unc,
                             args.R_far, args.tol, args.mu_tol, args.freqs, progress=not args.quiet)
    with atomic_write(out.with_suffix(".json"), "--out") as fh:
        fh.write(json.dumps(data, indent=2) + "\n")
    plot_map(data, out)
    print(f"{'m_C [kg]':>9} {'stable down to R':>17} {'unstable at R':>14}  run verdict there")
    for r in data["nonlinear"]:
        u = "-" if r["R_unstable"] is None else f"{r['R_unstable']:.0f}"
        there = run_verdict(r["at_unstable"]) if r.get("at_unstable") else ""
        print(f"{r['m_C']:>9.1f} {r['R_stable']:>17.0f} {u:>14}  {there}")
    for r in data["mu"]:
        print(f"mu, m_C in [{r['m_range'][0]:g}, {r['m_range'][1]:g}] kg: robustly stable down to R = "
              f"{r['R_stable']:.0f} ({r['analyses']} analyses)")
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0

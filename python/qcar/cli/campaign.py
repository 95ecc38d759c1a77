"""``qcar campaign``: Monte Carlo campaigns on Dask, their verdict, and the stability map.

    qcar campaign run CAMPAIGN.toml --out RESULTS [--certificate CERT.json --trust KEY.pub]
                      [--scheduler local|tcp://HOST:8786] [--workers 2] [--resume]
    qcar campaign report RESULTS [--certificate CERT.json] [--trust KEY.pub] [--json]
    qcar campaign map --out MAP.png [--mass 45:125:10] [--roads LIST] [--friction on,off]
                      [--boundaries off,screening,zames-falb] [--cache DIR] [--scheduler ...]

A certificate is verified as the HIL gate verifies it (signature by a trusted key: --trust or the
rig's RIG.gate.toml; its proof; rig, controller and Ts; dates) before any run or verdict.
"""
from __future__ import annotations

import json
import sys

from qcar.campaign.stabmap import BOUNDARIES, ROADS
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

    m = sub.add_parser("map", allow_abbrev=False, help="stability map: nonlinear limits of R over m_C (roads, "
                                                       "friction on/off) beside the certified boundaries")
    m.add_argument("--out", required=True, metavar="PNG", help="figure to write (the data go beside it as .json "
                                                               "and the table as .csv)")
    m.add_argument("--mass", default="45:125:10", metavar="KG",
                   help="masses (45:125:10); the boundaries' sub-ranges lie between neighbouring masses")
    m.add_argument("--roads", default=",".join(ROADS), metavar="LIST", help=f"test roads ({','.join(ROADS)})")
    m.add_argument("--friction", default="on,off", metavar="LIST", help="the rig's strut friction: on, off or on,off (on,off)")
    m.add_argument("--boundaries", default=",".join(BOUNDARIES), metavar="LIST",
                   help="certified boundaries: off (mu, friction-free), screening (mu, friction screening), "
                        f"zames-falb (absolute stability, gridded at the masses), or none ({','.join(BOUNDARIES)})")
    m.add_argument("--duration", type=float, default=3.0, metavar="S", help="test run before the quiet road (3)")
    m.add_argument("--road-seed", type=int, default=1, metavar="N", help="seed of the random roads (1)")
    m.add_argument("--R-far", type=float, default=-20000.0, metavar="R", help="wide bracket's far end (-20000)")
    m.add_argument("--tol", type=float, default=100.0, metavar="R", help="nonlinear bisection tolerance (100)")
    m.add_argument("--seed-step", type=float, default=0.03, metavar="FRAC",
                   help="half width of a bracket seeded from the neighbouring mass (sub-range), relative (0.03)")
    m.add_argument("--no-seed", action="store_true", help="every bisection on the wide bracket (a reference)")
    m.add_argument("--seed-nonlinear", action="store_true",
                   help="seed the nonlinear bisections too (fewer runs, each slower: off by default)")
    m.add_argument("--mu-tol", type=float, default=100.0, metavar="R", help="mu bisection tolerance (100)")
    m.add_argument("--param-unc", type=float, default=0.0, metavar="ETA", help="mu: strut uncertainty (0)")
    m.add_argument("--input-unc", type=float, default=0.05, metavar="LEVEL", help="mu: input uncertainty (0.05)")
    m.add_argument("--freqs", type=int, default=220, metavar="N", help="mu: frequencies per analysis (220, as qcar mu)")
    m.add_argument("--zf-order", type=int, default=4, metavar="N", help="Zames-Falb: FIR multiplier order (4)")
    m.add_argument("--zf-tol", type=float, default=250.0, metavar="R", help="Zames-Falb bisection tolerance (250)")
    m.add_argument("--cache", metavar="DIR", help="where boundary results are kept and reused (default: beside "
                                                  "--out, MAP.cache); 'none' for no cache")
    m.add_argument("--from-cache", action="store_true", help="compute nothing: the map of what the cache holds "
                                                              "(the rest is listed as missing)")
    options.add_rig(m)
    _add_scheduler(m)
    m.add_argument("--quiet", action="store_true", help="no progress lines")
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


def _list(text: str, option: str, allowed=None) -> tuple:
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if allowed is not None:
        bad = [t for t in items if t not in allowed]
        if bad:
            raise UsageError(f"{option} {text!r}: {bad[0]!r} is not one of {', '.join(allowed)}")
    return items


def _map_spec(args, p):
    from qcar.campaign.stabmap import MapSpec
    from qcar.plant.roads import RoadError, parse_road_spec
    from qcar.plant.simulation import QUIET_ROAD

    masses = tuple(options.masses(args.mass))
    lo, hi = float(p.payload.m_min), float(p.payload.m_max)
    for m in masses:
        if not lo <= m <= hi:
            raise UsageError(f"--mass {args.mass!r}: {m:g} kg is outside the rig's payload range {lo:g}..{hi:g} kg")
    roads = _list(args.roads, "--roads")
    if not roads:
        raise UsageError("--roads: give at least one road (e.g. bump:0.05:0.5)")
    for r in roads:
        try:
            parse_road_spec(r, duration=args.duration, seed=args.road_seed)
        except (RoadError, ValueError) as e:
            raise UsageError(f"--roads {r!r}: {e}") from None
    frictions = _list(args.friction, "--friction", ("on", "off"))
    boundaries = () if args.boundaries.strip() == "none" else _list(args.boundaries, "--boundaries", BOUNDARIES)
    if not frictions:
        raise UsageError("--friction: on, off or on,off")
    if ("on" in frictions or {"screening", "zames-falb"} & set(boundaries)) and p.friction.model == "none":
        raise UsageError(f"--friction on / --boundaries screening,zames-falb: the rig {p.source} has no strut "
                         "friction (friction.model = 'none'); use --friction off --boundaries off")
    if boundaries and len(masses) < 2:
        raise UsageError(f"--mass {args.mass!r}: the boundaries need two masses or more (or --boundaries none)")
    checks = ((-1e6 < args.R_far < 0, f"--R-far {args.R_far:g}: must be in (-1e6, 0)"),
              (args.tol > 0 and args.mu_tol > 0 and args.zf_tol > 0, "--tol, --mu-tol and --zf-tol must be > 0"),
              (0 < args.seed_step < 1, f"--seed-step {args.seed_step:g}: must be in (0, 1)"),
              (1 <= args.zf_order <= 20, f"--zf-order {args.zf_order}: must be 1..20"),
              (args.duration > 0, f"--duration {args.duration:g}: must be > 0"))
    for ok, why in checks:
        if not ok:
            raise UsageError(why)
    options.check_freqs(args.freqs)
    options.level("--param-unc", args.param_unc)
    options.level("--input-unc", args.input_unc)
    return MapSpec(masses=masses, roads=roads, frictions=frictions, boundaries=boundaries, duration=args.duration,
                   settle=QUIET_ROAD, road_seed=args.road_seed, R_far=args.R_far, tol=args.tol,
                   seed_step=args.seed_step, seeded=not args.no_seed, seed_nonlinear=args.seed_nonlinear, mu_tol=args.mu_tol, freqs=args.freqs,
                   param_unc=args.param_unc, input_unc=args.input_unc, zf_order=args.zf_order, zf_tol=args.zf_tol)


def cmd_map(args) -> int:
    from qcar.campaign import connect
    from qcar.campaign.maptable import build, markdown, plot, write_files
    from qcar.campaign.stabmap import MapCache, run_map
    from qcar.io.outfiles import check_output

    p = options.load_rig(args.rig)
    spec = _map_spec(args, p)
    out = check_output(args.out, "--out")           # every file checked before the work, not after
    check_output(out.with_suffix(".json"), "--out")
    check_output(out.with_suffix(".csv"), "--out")
    cache = None if args.cache == "none" else (args.cache or out.with_suffix(".cache"))
    if args.from_cache:
        if cache is None:
            raise UsageError("--from-cache needs a cache (not --cache none)")
        data = run_map(None, p, spec, MapCache(cache), progress=not args.quiet, compute=False)
    else:
        with connect(args.scheduler, args.workers) as client:
            if not args.quiet:
                print(f"qcar campaign map: Dask dashboard {client.dashboard_link}", file=sys.stderr, flush=True)
            data = run_map(client, p, spec, MapCache(cache), progress=not args.quiet)
    table = build(data)
    write_files(data, table, out.with_suffix(".json"), out.with_suffix(".csv"))
    plot(data, table, out)
    print("\n".join(markdown(data, table)))
    far = [(row["m_C"], m) for row in table["masses"] for m, b in row["boundaries"].items()
           if b["inside"] is False or (b["margin_pct"] or 0) > table["far_inside_pct"]]
    if far:
        print("boundary outside the nonlinear limit or more than 20 % inside it at: "
              + ", ".join(f"{m:g} kg ({b})" for m, b in far))
    if data["missing"]:
        print(f"not in the cache, left out ({len(data['missing'])}): " + "; ".join(data["missing"]))
    print(f"{len(data['nonlinear'])} nonlinear limits, {len(data['mu'])} mu and {len(data['zames_falb'])} "
          f"Zames-Falb boundaries in {data['seconds']:.1f} s; wrote {out}, {out.with_suffix('.json')} and "
          f"{out.with_suffix('.csv')}")
    return 0

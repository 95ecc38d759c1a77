"""The ``qcar`` command line: trim, simulate, demo, hil."""
from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "parse_masses"]


class CliError(ValueError):
    """Bad command-line input: printed without a traceback, exit code 2."""


def parse_masses(text: str) -> list[float]:
    """'45', '45,85,125', '45:125' (step 10) or '45:125:20' -> masses [kg]."""
    try:
        parts = [float(x) for x in text.split(":" if ":" in text else ",")]
    except ValueError:
        raise CliError(f"--mass {text!r}: use a number, a list 45,85,125 or a range 45:125[:step] (kg)") from None
    if ":" in text:
        if len(parts) not in (2, 3):
            raise CliError(f"--mass {text!r}: a range is lo:hi or lo:hi:step (kg)")
        lo, hi = parts[0], parts[1]
        step = parts[2] if len(parts) == 3 else 10.0
        if not (step > 0 and hi >= lo):
            raise CliError(f"--mass {text!r}: need lo <= hi and a step > 0 (e.g. 45:125:10)")
        n = int(math.floor((hi - lo) / step + 1e-9))
        values = [lo + i * step for i in range(n + 1)]
        if values[-1] < hi - 1e-9:
            values.append(hi)
    else:
        values = parts
    for v in values:
        if not (math.isfinite(v) and v > 0):
            raise CliError(f"--mass {text!r}: masses must be positive, finite kg")
    return values


def _load_rig(path):
    import qcar

    return qcar.Params.from_toml(path) if path else qcar.Params.testrig()


# ---- qcar trim --------------------------------------------------------------------------------

def cmd_trim(args) -> int:
    import qcar

    p = _load_rig(args.rig)
    masses = parse_masses(args.mass)
    rows = [qcar.trim(p, m) for m in masses]
    if args.json:
        print(json.dumps([{"m_C": t.m_C, "phi0_deg": t.phi0_deg, "F_S0": t.F_S0, "l_S0": t.l_S0, "z_C0": t.z_C0,
                           "F_R0": t.F_R0} for t in rows], indent=2))
        return 0
    if p.spring.free_length == 0.0:
        how = (f"spring preload calibrated to phi0 = {p.spring.calib_phi0_deg:g} deg at "
               f"{p.spring.calib_m_C:g} kg")
    else:
        how = f"spring free length {1e3 * p.spring.free_length:g} mm (from the file)"
    print(f"trim of {p.source}: {how}")
    print(f"{'m_C [kg]':>9} {'phi0 [deg]':>11} {'F_S0 [N]':>10} {'l_S0 [mm]':>10} {'z_C0 [mm]':>10} {'F_R0 [N]':>10}")
    for t in rows:
        print(f"{t.m_C:>9.1f} {t.phi0_deg:>11.3f} {t.F_S0:>10.1f} {1e3 * t.l_S0:>10.2f} {1e3 * t.z_C0:>10.2f} "
              f"{t.F_R0:>10.1f}")
    return 0


# ---- qcar simulate ----------------------------------------------------------------------------

def _road(spec, duration, seed, speed):
    import qcar

    return qcar.roads.parse_road_spec(spec, duration=duration, seed=seed, speed=speed)


def cmd_simulate(args) -> int:
    import qcar
    from qcar.report import metrics_table

    p = _load_rig(args.rig)
    masses = parse_masses(args.mass)
    ctrls = [qcar.controllers.parse_controller_spec(c) for c in (args.controller or ["passive"])]
    roads = [_road(r, args.duration, args.seed, args.speed) for r in (args.road or ["iso8608:C"])]
    n = len(masses) * len(ctrls) * len(roads)
    _check_outputs(args, single=n == 1)
    if n == 1:
        res = qcar.simulate(p, masses[0], road=roads[0], controller=ctrls[0], t_end=args.duration, Ts=args.Ts,
                            dt=args.dt, solver=args.solver, seed=args.noise_seed)
        rows = [dict(case=f"{masses[0]:g} kg {ctrls[0].spec} {roads[0].name}", **res.metrics())]
        if args.out:
            _write_rows(args.out, rows)
        if args.signals:
            res.to_csv(args.signals)
        if args.plot:
            from qcar.report import plot_passive_vs_active
            base = qcar.simulate(p, masses[0], road=roads[0], controller="passive", t_end=args.duration, Ts=args.Ts,
                                 dt=args.dt, solver=args.solver, seed=args.noise_seed)
            plot_passive_vs_active(base, res, args.plot, title=f"{masses[0]:g} kg, {roads[0].name}")
        ended = [(res.ended if res.ended != "completed" or res.stable else "not settled (self-sustained "
                  "oscillation)", res.reason)]
    else:
        batch = qcar.simulate_batch(p, masses, ctrls, roads, t_end=args.duration, Ts=args.Ts, dt=args.dt,
                                    solver=args.solver, seed=args.noise_seed, threads=args.threads,
                                    progress=not args.json)
        rows = [dict(case=f"{r['m_C']:g} kg {r['controller']} {r['road'].split(' ')[0]}", **r) for r in batch.rows()]
        if args.out:
            batch.to_csv(args.out)
        ended = [(r["ended"] if r["ended"] != "completed" or r["stable"] else "not settled (self-sustained "
                  "oscillation)", r["reason"]) for r in batch.rows()]
    if args.json:
        print(json.dumps([{k: (float(v) if isinstance(v, (np.floating, float)) else str(v)) for k, v in r.items()}
                          for r in rows], indent=2))
    else:
        print(metrics_table(rows))
        for (e, why), r in zip(ended, rows):
            if e != "completed":
                print(f"{r['case']}: {e} {why}")
    return 0


def _write_rows(path, rows) -> None:
    import csv
    import os

    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _check_outputs(args, single: bool):
    """Refuse output options that cannot be honoured, before any work is done."""
    if not single:
        for name in ("signals", "plot"):
            if getattr(args, name, None):
                raise CliError(f"--{name} needs a single run (one mass, controller and road); "
                               "use --out CSV for the table of a batch")
    for name in ("signals", "plot", "out"):
        path = getattr(args, name, None)
        if path and not Path(path).resolve().parent.is_dir():
            raise CliError(f"--{name} {path}: the directory {Path(path).resolve().parent} does not exist")


# ---- qcar demo --------------------------------------------------------------------------------

def cmd_demo(args) -> int:
    """The main job: the paper's rig at 45 kg, passive vs R = -3000 (simulation), the μ certificate of
    R = -3000 over the payload range, and the controller on the virtual rig over CAN through the gate."""
    import qcar
    from qcar.report import metrics_table, plot_passive_vs_active

    p = _load_rig(args.rig)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m, R, T = 45.0, -3000.0, args.duration
    tr = qcar.trim(p, m)
    print(f"qcar demo: the seed paper's rig at m_C = {m:g} kg (phi0 = {tr.phi0_deg:.2f} deg, "
          f"F_S0 = {tr.F_S0:.0f} N), passive vs velocity feedback R = {R:g} N s/m")
    roads = [qcar.roads.iso8608("C", speed=10.0, duration=T, seed=1),
             qcar.roads.bump(0.05, 0.5, speed=10.0, t_start=0.5, duration=3.0)]
    rows = []
    for road in roads:
        t_end = min(T, road.duration)
        t_end = math.floor(t_end / 1e-3 + 1e-9) * 1e-3
        pas = qcar.simulate(p, m, road=road, controller="passive", t_end=t_end)
        act = qcar.simulate(p, m, road=road, controller=f"velocity:{R:g}", t_end=t_end)
        short = road.name.split(" ")[0]
        for res, label in ((pas, "passive"), (act, f"R = {R:g}")):
            rows.append(dict(case=f"{short:<10} {label}", **res.metrics()))
        fig = out / f"fig8_{short.replace(':', '_')}.png"
        plot_passive_vs_active(pas, act, fig, title=f"z_C(t), m_C = {m:g} kg, {road.name} (paper Fig. 8 style)")
        print(f"  wrote {fig}")
    print(metrics_table(rows))
    for a, b in zip(rows[::2], rows[1::2]):
        print(f"  {b['case']} vs passive: chassis displacement {_change(a, b, 'rms_z_C')}, acceleration "
              f"{_change(a, b, 'rms_acc')}, suspension travel {_change(a, b, 'rms_travel')}, "
              f"dynamic tyre load {_change(a, b, 'rms_tyre')}")
    if args.skip_hil:
        return 0
    return _demo_gate_and_hil(args, p, out, m, R)


def _demo_gate_and_hil(args, p, out: Path, m: float, R: float) -> int:
    """The rest of the main job: a μ certificate for R over the payload range, then the controller on
    the (virtual) rig over the CAN bus, through the gate."""
    from qcar import certificate
    from qcar.hil import cli as hil_cli
    from qcar.mu_cli import add_analysis_arguments, analyse_gain

    mu_parser = argparse.ArgumentParser()
    add_analysis_arguments(mu_parser)  # qcar certify's defaults (reduced LFR, paper's input weight)
    summary, _ = analyse_gain(mu_parser.parse_args(["--freqs", "60"]), p, R, quiet=True)
    cert_path = out / "certificate.json"
    certificate.save(certificate.make_certificate(p, args.rig or "built-in test rig", f"velocity:{R:g}", summary),
                     cert_path)
    mu = summary["mu_upper_peak"]
    print(f"mu analysis (reduced LFR, m_C in [{summary['mass_range'][0]:g}, {summary['mass_range'][1]:g}] kg, "
          f"input uncertainty (s+20)/(s+400)): mu upper peak {mu:.3f}, lower {summary['mu_lower_peak']:.3f} -> "
          f"{'robustly stable' if summary['robustly_stable'] else 'NOT robustly stable'}; wrote {cert_path}")
    parser = argparse.ArgumentParser()
    hil_cli.add_arguments(parser)
    hil_args = ["--controller", f"velocity:{R:g}", "--mass", f"{m:g}", "--road", "iso8608:C", "--duration", "3",
                "--certificate", str(cert_path), "--log-dir", str(out / "hil"), "--quiet"]
    if args.rig:
        hil_args += ["--rig", args.rig]
    code = hil_cli.run(parser.parse_args(hil_args))
    if code == 0:
        print(f"HIL (lockstep, CAN bus, gate passed): 3 s at {m:g} kg; bus.log, signals and summary.json in "
              f"{out / 'hil'}")
    return code


def _change(before, after, key) -> str:
    return f"{100.0 * (after[key] / before[key] - 1.0):+.0f} %"


# ---- qcar certify -----------------------------------------------------------------------------

def cmd_certify(args) -> int:
    """μ analysis of the controller on the rig, written as a certificate for `qcar hil`'s gate."""
    import qcar
    from qcar import certificate
    from qcar.mu_cli import analyse_gain

    p = _load_rig(args.rig)
    ctrl = qcar.controllers.parse_controller_spec(args.controller)
    if not isinstance(ctrl, qcar.controllers.VelocityFeedback):
        raise CliError(f"--controller {args.controller!r}: qcar certify analyses velocity feedback "
                       "(velocity:R) so far; state-space controllers cannot be certified yet")
    out_path = Path(args.out)
    if not out_path.resolve().parent.is_dir():
        raise CliError(f"--out {args.out}: the directory {out_path.resolve().parent} does not exist")
    summary, _ = analyse_gain(args, p, ctrl.R, quiet=False)
    cert = certificate.make_certificate(p, args.rig or "built-in test rig (qcar.Params.testrig())", ctrl.spec,
                                        summary)
    certificate.save(cert, out_path)
    mu = summary["mu_upper_peak"]
    verdict = "robustly stable: the gate will let it on the loop" if cert["robustly_stable"] else \
        "NOT robustly stable: the gate will refuse it"
    print(f"qcar certify: {ctrl.spec} on m_C in [{summary['mass_range'][0]:g}, {summary['mass_range'][1]:g}] kg: "
          f"mu upper peak {'inf' if mu is None else f'{mu:.4f}'} -> {verdict}; wrote {out_path}")
    return 0


# ---- entry ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    # No abbreviated options: "--mas" must be an error, not quietly "--mass".
    parser = argparse.ArgumentParser(prog="qcar", allow_abbrev=False, description="Robust active-suspension control on a nonlinear "
                                     "quarter-car test rig: simulate, analyse (mu), run it on a CAN bus.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    sub.add_parser = functools.partial(sub.add_parser, allow_abbrev=False)

    t = sub.add_parser("trim", help="static equilibrium vs payload (phi0, F_S0, l_S0)")
    t.add_argument("--rig", metavar="TOML", help="rig parameter file (default: the paper's rig)")
    t.add_argument("--mass", default="45:125:10", metavar="KG", help="mass, list or range lo:hi[:step] (45:125:10)")
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(func=cmd_trim)

    s = sub.add_parser("simulate", help="nonlinear simulation (one case, or a parallel batch over "
                                        "masses x controllers x roads)")
    s.add_argument("--rig", metavar="TOML", help="rig parameter file (default: the paper's rig)")
    s.add_argument("--mass", default="45", metavar="KG", help="mass, list or range (45)")
    s.add_argument("--controller", action="append", metavar="SPEC",
                   help="passive, velocity:R (N s/m) or a state-space .toml; repeatable (passive)")
    s.add_argument("--road", action="append", metavar="SPEC",
                   help="iso8608:C, iso8608:C:20, bump:H:L, flat, csv:FILE; repeatable (iso8608:C)")
    s.add_argument("--speed", type=float, default=10.0, metavar="M/S", help="driving speed for roads [m/s] (10)")
    s.add_argument("--duration", type=float, default=10.0, metavar="S", help="simulated time [s] (10)")
    s.add_argument("--seed", type=int, default=1, help="road seed (1)")
    s.add_argument("--noise-seed", type=int, default=0, help="sensor-noise seed (0)")
    s.add_argument("--solver", choices=("fixed", "cvode"), default="fixed", help="stepper (fixed)")
    s.add_argument("--dt", type=float, default=1e-4, metavar="S", help="fixed step [s] (1e-4)")
    s.add_argument("--Ts", type=float, default=1e-3, metavar="S", help="controller sample time [s] (1e-3)")
    s.add_argument("--threads", type=int, default=None, help="batch threads (all cores)")
    s.add_argument("--signals", metavar="CSV", help="write all signals of a single run as CSV")
    s.add_argument("--plot", metavar="PNG", help="plot z_C(t) of a single run against the passive rig")
    s.add_argument("--out", metavar="CSV", help="write the batch result table as CSV")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="the main job: paper rig at 45 kg, passive vs R = -3000, its mu certificate "
                                    "and a HIL run through the gate")
    d.add_argument("--rig", metavar="TOML", help="rig parameter file (default: the paper's rig)")
    d.add_argument("--out", default="out", metavar="DIR", help="output directory (out)")
    d.add_argument("--duration", type=float, default=10.0, metavar="S", help="length of the random-road run (10)")
    d.add_argument("--skip-hil", action="store_true", help="stop after the simulations (no mu analysis, no HIL)")
    d.set_defaults(func=cmd_demo)

    from qcar import mu_cli

    c = sub.add_parser("certify", help="mu robust-stability certificate for a controller (the HIL gate)")
    c.add_argument("--controller", required=True, metavar="SPEC", help="velocity:R (N s/m)")
    c.add_argument("--out", required=True, metavar="JSON", help="certificate file to write")
    mu_cli.add_analysis_arguments(c)
    c.set_defaults(func=cmd_certify)

    try:
        from qcar.hil import cli as hil_cli
    except ImportError as e:  # the HIL runtime needs python-can and cantools
        hil_cli = None
        hil_error = str(e)
    h = sub.add_parser("hil", help="run the rig and a controller over a CAN bus (HIL-style)")
    if hil_cli is not None:
        hil_cli.add_arguments(h)
        h.set_defaults(func=lambda a: hil_cli.run(a))
    else:
        h.set_defaults(func=lambda a: _missing("hil", hil_error))
    from qcar import mu_cli  # robust stability over the payload range (qcar.uncertainty)

    mu = sub.add_parser("mu", help="mu robust-stability analysis of F_act = R z_C_dot over a payload range")
    mu_cli.add_arguments(mu)
    mu.set_defaults(func=mu_cli.run)
    from qcar import synth_cli  # robust controller synthesis (qcar.synthesis)

    sy = sub.add_parser("synth", help="robust controller synthesis (H-infinity / D-K) over a payload range")
    synth_cli.add_arguments(sy)
    sy.set_defaults(func=synth_cli.run)
    return parser


def _missing(what, why) -> int:
    print(f"qcar {what}: unavailable ({why})", file=sys.stderr)
    return 1


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from qcar.controllers import ControllerError
    from qcar.params import ParamsError
    from qcar.roads import RoadError

    try:
        return int(args.func(args) or 0)
    except (CliError, ParamsError, RoadError, ControllerError, ValueError) as e:
        print(f"qcar {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"qcar {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

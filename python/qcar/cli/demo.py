"""``qcar demo``: the main job (qcar.demo's steps), printed as it goes: the paper's rig at 45 kg,
passive vs R = -3000 (simulation), the μ certificate of R = -3000 over the payload range, the
controller on the virtual rig over CAN through the gate; then a synthesised controller: its
certificate, the comparison on the nonlinear rig and its gated HIL run."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from qcar.cli import options

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    a = parser.add_argument
    options.add_rig(parser)
    a("--out", default="out", metavar="DIR", help="output directory (out)")
    a("--duration", type=float, default=10.0, metavar="S", help="length of the random-road run (10)")
    a("--skip-hil", action="store_true", help="no HIL run (the simulations and the mu certificate only)")
    a("--skip-mu", action="store_true",
      help="stop after the simulations (no mu analysis, hence no HIL: the gate needs the certificate)")
    a("--skip-synth", action="store_true",
      help="no controller synthesis (by default the demo then synthesises, certifies, compares "
           "and runs on the gated HIL a controller for the whole payload range)")


def _hil(spec, controller, cert, key, log_dir) -> int:
    from qcar import demo
    from qcar.hil import summary_lines

    session, summary, code = demo.gated_hil(spec, controller, cert, key, log_dir)
    for line in summary_lines(summary, session.log_dir):
        print(line, file=sys.stderr)
    return code


def run(args) -> int:
    import qcar
    from qcar import demo
    from qcar.io.outfiles import check_output_dir
    from qcar.io.report import metrics_table

    options.check_duration(args.duration)
    p = options.load_rig(args.rig)
    out = check_output_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = demo.DemoSpec(params=p, out=out, rig_path=args.rig, duration=args.duration)
    m, R = spec.mass, spec.gain
    tr = qcar.trim(p, m)
    print(f"qcar demo: the seed paper's rig at m_C = {m:g} kg (phi0 = {tr.phi0_deg:.2f} deg, "
          f"F_S0 = {tr.F_S0:.0f} N), passive vs velocity feedback R = {R:g} N s/m")
    t0 = time.perf_counter()
    sims = demo.simulations(spec, on_figure=lambda fig: print(f"  wrote {fig}"))
    print(metrics_table(sims.rows))
    for case, change in sims.changes():
        print(f"  {case} vs passive: chassis displacement {change['rms_z_C']:+.0f} %, acceleration "
              f"{change['rms_acc']:+.0f} %, suspension travel {change['rms_travel']:+.0f} %, "
              f"dynamic tyre load {change['rms_tyre']:+.0f} %")
    print(f"simulations: {len(sims.rows)} runs ({_took(t0)})")
    if args.skip_mu:
        return 0
    t0 = time.perf_counter()
    key = demo.demo_key(spec)
    cert_path, summary = demo.certify_gain(spec, key)
    print(f"mu analysis (reduced LFR, m_C in [{summary['mass_range'][0]:g}, {summary['mass_range'][1]:g}] kg, "
          f"input uncertainty (s+20)/(s+400), friction screening): mu upper peak {summary['mu_upper_peak']:.3f}, lower "
          f"{summary['mu_lower_peak']:.3f} -> "
          f"{'robustly stable' if summary['robustly_stable'] else 'NOT robustly stable'}; wrote {cert_path} "
          f"(signed with the demo key {key.private}; {_took(t0)})")
    if not args.skip_hil:
        t0 = time.perf_counter()
        code = _hil(spec, f"velocity:{R:g}", cert_path, key, out / "hil")
        if code != 0:
            return code
        print(f"HIL (lockstep, CAN bus, gate passed): 3 s at {m:g} kg; bus.log, signals and summary.json in "
              f"{out / 'hil'} ({_took(t0)})")
    if args.skip_synth:
        return 0
    return _synthesis(spec, key, out, skip_hil=args.skip_hil)


def _took(t0: float) -> str:
    """The wall time since t0, as every step prints it."""
    return f"{time.perf_counter() - t0:.1f} s"


def _synthesis(spec, key, out: Path, skip_hil: bool) -> int:
    from qcar import demo
    from qcar.io.report import compare_table

    d = demo.synthesise_demo(spec)
    r, lo, hi = d.result, d.spec.m_range[0], d.spec.m_range[1]
    print(f"synthesis (qcar synth --method hinf, m_C in [{lo:g}, {hi:g}] kg, strut 40 %, input 20 %): "
          f"gamma {r.best.gamma:.3f}, mu (complex cover) {r.best.mu_upper:.3f}, order {r.full_order} -> {r.order}, "
          f"Tustin at 1 ms; wrote {d.path} ({d.seconds:.1f} s)")
    cert_path, res, seconds = demo.certify_design(spec, d, key)
    mu = res["mu_upper_peak"]
    print(f"certify (sampled-data loop, ZOH and one-sample delay, friction screening): RS mu upper peak "
          f"{'inf' if mu is None else f'{mu:.3f}'} -> "
          f"{'robustly stable' if res['robustly_stable'] else 'NOT robustly stable'}; wrote {cert_path} "
          f"({seconds:.1f} s)")
    cmp, seconds = demo.compare_design(spec, d)
    print(f"compare on the nonlinear rig (ISO 8608 C at 10 m/s, {spec.duration:g} s, seed 1; {seconds:.1f} s):")
    print(compare_table(cmp.table))
    if skip_hil:
        return 0
    t0 = time.perf_counter()
    hil_dir = out / "hil_mu_demo"
    code = _hil(spec, str(d.path), cert_path, key, hil_dir)
    if code == 0:
        print(f"HIL of the synthesised controller (lockstep, CAN bus, gate passed): 3 s at {spec.mass:g} kg; logs in "
              f"{hil_dir} ({_took(t0)})")
    return code

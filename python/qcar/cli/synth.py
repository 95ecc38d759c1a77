"""``qcar synth``: robust controller synthesis over a payload range (qcar.synthesis).

    qcar synth --mass 45:125 [--weights FILE] [--param-unc 0.4] [--input-unc 0.2]
               [--method hinf|dk|dgk] [--skew] [--order N] [--iterations N] [--lfr paper|reduced]
               [--measure z_C_ddot,phi,z_C_dot] [--friction on|off] [--freqs N] [--plot PNG]
               --out CTRL.toml [--json]

Prints the iteration table (iteration, gamma of the K step, mu upper peak, D order,
controller order) as the iterations finish, then the exported discrete controller's RS and
RP mu on the sampled-data loop and (friction on) the locked strut's mode.  The file's
[provenance] records the friction model, so qcar certify and qcar mu --rp analyse the model the
design covered.  Every input is checked before any work; bad input: one line,
exit 2, nothing written.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from qcar.cli import options
from qcar.cli.main import UsageError

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    options.add_mass_range(parser)
    parser.add_argument("--weights", default=None, metavar="TOML", help="performance weights (default rig/weights.toml)")
    options.add_uncertainty(parser, param_unc=0.4, input_unc=0.2, lfr=False)
    parser.add_argument("--friction", choices=("on", "off"), default="on",
                        help="the strut friction's screening model as in qcar mu and certify: an added strut "
                             "damping 0..D_max N s/m as a real parameter, and the locked strut checked on the "
                             "result (on, default); off: the seed paper's friction-free model")
    parser.add_argument("--method", choices=("hinf", "dk", "dgk"), default="dk",
                        help="hinf: one H-infinity step on the nominal plant; dk: D-K iteration on the complex "
                             "cover (default); dgk: D-G-K iteration, mixed mu (real strut and payload parameters)")
    parser.add_argument("--skew", action="store_true",
                        help="skew-mu synthesis: delta_TP (the payload) held in [-1, 1] while the strut, input and "
                             "performance blocks scale; the mu column is then the skew mu")
    parser.add_argument("--order", type=int, default=None, metavar="N",
                        help="controller order after balanced truncation (default: the smallest within 2 %% of "
                             "the full controller's mu)")
    parser.add_argument("--iterations", type=int, default=5, metavar="N", help="most D-K iterations (default 5)")
    parser.add_argument("--lfr", choices=("paper", "reduced"), default="reduced",
                        help="trim-point LFR (default reduced; paper has 60+ delta_TP channels: slow)")
    parser.add_argument("--measure", default="z_C_ddot,z_C_dot", metavar="NAMES",
                        help="measurements, a comma-separated subset of z_C_ddot,phi,z_C_dot (default z_C_ddot,z_C_dot)")
    parser.add_argument("--Ts", type=float, default=1e-3, metavar="S", help="the loop's sample time [s] (default 0.001)")
    options.add_rig(parser)
    parser.add_argument("--freqs", type=int, default=200, metavar="N",
                        help="frequencies of the sampled-data check, 1 rad/s .. Nyquist (default 200)")
    parser.add_argument("--plot", metavar="PNG", help="draw the RS and RP mu bounds of the sampled-data loop")
    parser.add_argument("--out", required=True, metavar="CTRL.toml", help="the controller file to write")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _check(args, p):
    """Every input checked before minutes of synthesis: (the uncertainty spec, measurements, weights)."""
    from qcar.synthesis import load_weights
    from qcar.synthesis.rig import MEASUREMENTS

    if args.skew and args.method == "dgk":
        raise UsageError("--skew with --method dgk: skew-mu synthesis runs on the complex cover; use --method dk")
    spec = options.uncertainty_spec(args, p, with_lfr=False).replace(lfr=args.lfr)
    if args.order is not None and args.order < 1:
        raise UsageError(f"--order {args.order}: must be >= 1")
    if not 1 <= args.iterations <= 50:
        raise UsageError(f"--iterations {args.iterations}: must be in 1..50")
    options.check_freqs(args.freqs)   # (before minutes of synthesis: the check's grid is allocated after it)
    if not (math.isfinite(args.Ts) and 0 < args.Ts <= 0.1):
        raise UsageError(f"--Ts {args.Ts!r}: must be in (0, 0.1] s")
    meas = [m.strip() for m in args.measure.split(",") if m.strip()]
    bad = [m for m in meas if m not in MEASUREMENTS]
    if bad or not meas or len(set(meas)) != len(meas):
        raise UsageError(f"--measure {args.measure!r}: use distinct names from {','.join(MEASUREMENTS)}")
    out = Path(args.out)
    if out.suffix != ".toml":
        raise UsageError(f"--out {args.out!r}: must end in .toml")
    from qcar.io.outfiles import check_output

    check_output(out, "--out")  # (before minutes of synthesis, not after)
    if args.plot:
        from qcar.io.report import check_figure

        check_figure(args.plot, "--plot")
    try:
        weights = load_weights(args.weights)
    except ValueError as exc:
        raise UsageError(f"--weights {exc}" if args.weights else str(exc)) from None
    return spec, meas, weights


def run(args) -> int:
    from qcar.io.jsonvalues import finite_or_none as fin
    from qcar.synthesis.design import export, synthesise
    from qcar.uncertainty import FRICTION_CLAIMS

    p = options.load_rig(args.rig)
    spec, meas, weights = _check(args, p)
    m_range = spec.m_range
    say = (lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else (lambda *a: print(*a, flush=True))
    say(f"qcar synth: {args.method}{' (skew mu, delta_TP fixed)' if args.skew else ''}, {args.lfr} LFR, m_C in [{m_range[0]:g}, {m_range[1]:g}] kg, "
        f"strut {100 * args.param_unc:g} %, input {100 * args.input_unc:g} %, measurements {','.join(meas)}, "
        f"friction {'screening' if spec.friction else 'none'}")
    say(f"{'iter':>4} {'gamma':>9} {'mu upper':>9} {'D order':>8} {'K order':>8} {'time [s]':>9}")
    t0 = time.perf_counter()

    def row(k, it):
        say(f"{k:4d} {it.gamma:9.4f} {it.mu_upper:9.4f} {it.d_order:8d} {it.k_order:8d} {it.seconds:9.1f}")

    def check_progress(i, n):  # the first pass over the grid (not the peak refinements)
        if n >= 20 and (i == n or i % max(1, n // 4) == 0):
            say(f"  sampled-data check: {i}/{n} frequencies")

    r = synthesise(p, spec, weights, method=args.method, iterations=args.iterations, order=args.order, kind=args.lfr,
                   measurements=meas, Ts=args.Ts, progress=row, check=True, check_progress=check_progress,
                   check_freqs=args.freqs, skew=args.skew)
    export(r, args.out, spec, weights, args.lfr)
    c = r.check
    say(f"best iterate: mu {r.best.mu_upper:.4f} (synthesis structure), controller order {r.full_order} -> "
        f"{r.order} (mu {r.mu_reduced:.4f}), Tustin at Ts = {args.Ts:g} s (pre-warp {r.peak_frequency:.1f} rad/s)")
    say(f"sampled-data loop (mixed mu, true structure): RS mu {c.rs_upper:.4f} ({'<' if c.rs_upper < 1 else '>='} 1), "
        f"RP mu {c.rp_upper:.4f} ({'<' if c.rp_upper < 1 else '>='} 1)")
    if r.locked is not None:
        fm = r.plant.friction
        say(f"friction screening: added strut damping 0..{fm.d_max:.4g} N s/m (real delta_f, mu >= {fm.rho:.4f} "
            f"on this loop); locked strut {'stable' if r.locked.stable else 'NOT stable'} (controller spectral "
            f"radius {r.locked.controller_radius:.6f}, locked rig's slowest real part {r.locked.rig_max_real:.3g} 1/s)")
    if args.skew:
        say(f"skew mu of the RP loop (delta_TP held in [-1, 1], the rest scaled): {c.skew_rp_upper:.4f} "
            f"(lower {c.skew_rp_lower:.4f}): the strut, input and performance blocks can grow by "
            f"1/{c.skew_rp_upper:.4f} = {1 / c.skew_rp_upper:.3f}x over the whole payload range")
    if args.plot:
        from qcar.synthesis.plots import plot_check

        plot_check(c, args.plot, f"{args.method}: sampled-data loop, m_C {m_range[0]:g}-{m_range[1]:g} kg, strut "
                   f"{100 * args.param_unc:g} %, input {100 * args.input_unc:g} %"
                   f"{', friction screened' if spec.friction else ''}, order {r.order}", nyquist=math.pi / args.Ts)
        say(f"wrote {args.plot}")
    say(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)")
    if args.json:
        print(json.dumps({"method": args.method, "mu_rp_peak": fin(c.rp_upper), "mu_rs_peak": fin(c.rs_upper),
                          "iterations": [{"gamma": it.gamma, "mu_upper": it.mu_upper} for it in r.iterations],
                          "order": r.order, "Ts": args.Ts, "out": str(args.out), "skew": bool(args.skew),
                          "friction": FRICTION_CLAIMS[bool(spec.friction)],
                          **({"locked_strut": r.locked.summary()} if r.locked is not None else {}),
                          **({"mu_skew_rp_peak": fin(c.skew_rp_upper)} if args.skew else {})}, indent=2))
    return 0

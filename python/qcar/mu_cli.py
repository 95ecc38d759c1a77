"""``qcar mu``: robust-stability analysis of F_act = R z_C_dot over a payload range.

    qcar mu --gain R --mass 45:125 [--param-unc 0.4] [--input-unc 0.2] [--lfr paper|reduced]
            [--plot out.png] [--json]
"""
from __future__ import annotations

import json
import math
import sys

__all__ = ["add_arguments", "add_analysis_arguments", "analyse_gain", "run", "parse_range"]


class MuCliError(ValueError):
    """Bad input for qcar mu (printed without a traceback, exit code 2)."""


def add_arguments(parser) -> None:
    parser.add_argument("--gain", required=True, metavar="R",
                        help="velocity-feedback gain R [N s/m] in F_act = R z_C_dot (the paper's R < 0)")
    add_analysis_arguments(parser)
    parser.add_argument("--plot", metavar="PNG", help="draw the mu bounds over frequency (paper Fig. 9 style)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_analysis_arguments(parser) -> None:
    """The analysis options shared by qcar mu and qcar certify."""
    parser.add_argument("--mass", default=None, metavar="LO:HI",
                        help="payload range [kg] (default: the rig's payload.m_min:m_max)")
    parser.add_argument("--param-unc", type=float, default=0.0, metavar="ETA",
                        help="relative spring and damper uncertainty eta_c = eta_d (0.4 = 40 %%; default 0)")
    parser.add_argument("--input-unc", type=float, default=0.05, metavar="LEVEL",
                        help="low-frequency actuator input uncertainty, weight (s + 400 LEVEL)/(s + 400) "
                             "(default 0.05: the paper's (s+20)/(s+400); 0: off)")
    parser.add_argument("--lfr", choices=("paper", "reduced"), default="reduced",
                        help="trim-point LFR: the paper's entry-by-entry one or the reduced one (default)")
    parser.add_argument("--order", type=int, default=2, help="rational fit order of the paper LFR (2)")
    parser.add_argument("--freqs", type=int, default=220, metavar="N",
                        help="log-spaced frequencies 1..3000 rad/s (refined around peaks; 220)")
    parser.add_argument("--rig", metavar="TOML", help="rig parameter file (default: the paper's rig)")


def parse_range(text: str | None, p) -> tuple[float, float]:
    """'LO:HI' [kg] inside the rig's payload range, LO < HI."""
    lo_ok, hi_ok = p.payload.m_min, p.payload.m_max
    if text is None:
        return float(lo_ok), float(hi_ok)
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise MuCliError(f"--mass {text!r}: use LO:HI in kg, e.g. 45:125") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise MuCliError(f"--mass {text!r}: masses must be finite")
    if not lo < hi:
        raise MuCliError(f"--mass {text!r}: the range is reversed or empty; need LO < HI")
    if lo < lo_ok or hi > hi_ok:
        raise MuCliError(f"--mass {text!r}: outside the rig's payload range payload.m_min:m_max = "
                         f"{lo_ok:g}:{hi_ok:g} kg")
    return lo, hi


def _gain(text) -> float:
    try:
        R = float(text)
    except (TypeError, ValueError):
        raise MuCliError(f"--gain {text!r}: must be a number in N s/m (e.g. -5000)") from None
    if not math.isfinite(R):
        raise MuCliError(f"--gain {text!r}: must be finite")
    return R


def _check_level(name, v, hi=1.0):
    if not (math.isfinite(v) and 0 <= v < hi):
        raise MuCliError(f"{name} {v!r}: must be in [0, {hi:g})")


def analyse_gain(args, p, R: float, quiet: bool = False):
    """The robust-stability analysis of F_act = R z_C_dot for the options in ``args`` (qcar mu and
    qcar certify share it). Returns (summary dict, analysis)."""
    import numpy as np

    from qcar import uncertainty as U

    m_range = parse_range(args.mass, p)
    _check_level("--param-unc", args.param_unc)
    _check_level("--input-unc", args.input_unc)
    if args.freqs < 20:
        raise MuCliError(f"--freqs {args.freqs}: need at least 20 frequencies")
    spec = U.UncertaintySpec(m_range=m_range, eta_c=args.param_unc, eta_d=args.param_unc,
                             input_unc=args.input_unc)
    plant = U.plant_lfr(p, spec, args.lfr, order=args.order)
    omega = np.geomspace(1.0, 3000.0, args.freqs)
    if not quiet:
        print(f"qcar: {args.lfr} LFR, {args.freqs} frequencies ...", file=sys.stderr, flush=True)
    a = U.analyse(p, spec, R, plant=plant, omega=omega)
    return _summary(a, R, spec, args.lfr, plant), a


def run(args) -> int:
    """qcar mu (errors, all ValueErrors, are reported by qcar.cli.main)."""
    import qcar

    p = qcar.Params.from_toml(args.rig) if args.rig else qcar.Params.testrig()
    R = _gain(args.gain)
    out, a = analyse_gain(args, p, R, quiet=args.json)
    m_range = out["mass_range"]
    if args.plot:
        from qcar.report import plot_mu_bounds

        plot_mu_bounds(a.omega, a.upper, a.lower, args.plot,
                       title=f"R = {R:g} N s/m, m_C in [{m_range[0]:g}, {m_range[1]:g}] kg, {args.lfr} LFR")
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _print(out)
    return 0


def _summary(a, R, spec, kind, plant) -> dict:
    fin = lambda v: (float(v) if math.isfinite(v) else None)
    return dict(gain=R, mass_range=list(spec.m_range), param_unc=spec.eta_c, input_unc=spec.input_unc, lfr=kind,
                mu_upper_peak=fin(a.mu_upper_peak), mu_lower_peak=fin(a.mu_lower_peak),
                robustly_stable=a.robustly_stable,
                margin=fin(1 / a.mu_upper_peak) if a.mu_upper_peak > 0 else None,
                critical_frequency=fin(a.critical_frequency),
                critical_frequency_hz=fin(a.critical_frequency / (2 * math.pi)),
                worst=a.worst, lfr_size=a.lfr_size, lfr_blocks=a.sizes,
                fit_max_rel_error=max((r["max_rel"] for r in plant.report), default=0.0),
                nominally_stable=bool(a.result.nominally_stable), n_frequencies=int(len(a.omega)),
                guarantee=getattr(a.result, "guarantee", "grid points only"))


def _print(o) -> None:
    verdict = "robustly stable" if o["robustly_stable"] else "NOT robustly stable"
    print(f"R = {o['gain']:g} N s/m, m_C in [{o['mass_range'][0]:g}, {o['mass_range'][1]:g}] kg, "
          f"{o['lfr']} LFR (Delta size {o['lfr_size']}: {o['lfr_blocks']})")
    if not o["nominally_stable"]:
        print("  the nominal closed loop (mid-range mass) is unstable: mu is infinite")
        return
    print(f"  mu upper peak {o['mu_upper_peak']:.4f}, lower peak {o['mu_lower_peak']:.4f} -> {verdict}"
          f" (margin {o['margin']:.3f} of the specified uncertainty)")
    print(f"  upper bound proved on: {o['guarantee']}")
    if o["critical_frequency"] is not None:
        print(f"  critical frequency {o['critical_frequency']:.1f} rad/s ({o['critical_frequency_hz']:.2f} Hz)")
    w = o["worst"]
    print(f"  worst: m_C = {w['m_C']:.1f} kg (delta_TP = {w['delta_TP']:+.3f}), c_C0 = {w['c_C0']:.0f} N/m, "
          f"d_C0 = {w['d_C0']:.0f} N s/m")

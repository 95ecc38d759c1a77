"""``qcar mu``: robust-stability analysis of a controller over a payload range.

    qcar mu (--gain R | --controller SPEC)... --mass 45:125 [--param-unc 0.4] [--input-unc 0.2]
            [--lfr paper|reduced] [--plot out.png] [--json] [--check] [--rp]

``--gain R`` is the paper's set-up (F_act = R z_C_dot, the digital loop as a 1.5 Ts Padé delay);
``--controller SPEC`` analyses any controller exactly as it runs (sampled at Ts, ZOH, one sample of
compute delay, on the unit circle). Both repeat; --plot overlays every analysis. The analyses are
qcar.uncertainty.analyse_gain / analyse_controller (qcar.synthesis.analyse_rp for --rp).
"""
from __future__ import annotations

import json
import math
import sys

from qcar.cli import options, plausible
from qcar.cli.main import EXIT_CHECK_FAILED, UsageError

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("--gain", action="append", default=[], metavar="R",
                        help="velocity-feedback gain R [N s/m] in F_act = R z_C_dot (the paper's R < 0), "
                             "analysed as the paper does (the digital loop as a 1.5 Ts Pade delay); repeatable")
    parser.add_argument("--controller", action="append", default=[], metavar="SPEC",
                        help="any controller (velocity:R or a state-space .toml) analysed exactly as it runs: "
                             "sampled at Ts, ZOH, one sample of compute delay, on the unit circle; repeatable")
    options.add_mu_analysis(parser)
    parser.add_argument("--plot", metavar="PNG", help="draw the mu bounds over frequency (paper Fig. 9 style; "
                                                       "the upper bound fully optimised at every frequency)")
    parser.add_argument("--json", action="store_true",
                        help="print JSON: a list with one object per analysis (also for one), each with the "
                             "frequency grid [rad/s], the fully optimised upper bound at every frequency (the "
                             "curve of --plot) and the lower bound where it was computed (mu_lower_computed says where)")
    parser.add_argument("--check", action="store_true", help="exit 1 unless every controller is robustly stable")
    parser.add_argument("--rp", action="store_true",
                        help="robust performance too, with the weights a qcar synth controller file was designed "
                             "for (its [provenance]: weights file and SHA-256), on the model it was designed on (its provenance's "
                             "friction; --friction has no effect); --controller CTRL.toml only")
    parser.add_argument("--scheduler", metavar="WHERE", help="split the mass range over Dask workers: 'local' "
                                                             "(LocalCluster on 127.0.0.1) or tcp://HOST:8786")
    parser.add_argument("--split", type=int, default=None, metavar="N",
                        help="with --scheduler: N equal mass sub-ranges (default: the number of workers)")
    parser.add_argument("--workers", type=int, default=2, metavar="N", help="worker processes of --scheduler local (2)")


def _note(text: str) -> None:
    """A progress line of the friction test on stderr (stdout stays the result, or the JSON)."""
    print(f"qcar mu: {text}", file=sys.stderr, flush=True)


def _gain(text) -> float:
    try:
        R = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"--gain {text!r}: must be a number in N s/m (e.g. -5000)") from None
    if not math.isfinite(R):
        raise UsageError(f"--gain {text!r}: must be finite")
    return R


class _Progress:
    """A progress bar on stderr for each analysis (none with --json)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet

    def __call__(self, label: str, work):
        from qcar.io.progress import Bar

        bar = None if self.quiet else Bar(label, unit="freq", cumulative=True)
        try:
            return work(bar)
        finally:
            if bar is not None:
                bar.close()


def run(args) -> int:
    import qcar
    from qcar import uncertainty as U
    from qcar.io.jsonvalues import finite_list

    p = options.load_rig(args.rig)
    if not (args.gain or args.controller):
        raise UsageError("qcar mu needs --gain R or --controller SPEC (each repeatable)")
    gains = [_gain(g) for g in args.gain]
    ctrls = [qcar.controllers.parse_controller_spec(c) for c in args.controller]
    options.check_controller_order(ctrls)
    if any(isinstance(c, qcar.controllers.Passive) for c in ctrls):
        raise UsageError("--controller passive: the passive rig has no feedback loop to analyse")
    spec = options.uncertainty_spec(args, p)
    options.check_freqs(args.freqs)
    if args.plot and not (args.scheduler or args.rp):   # (those two refuse --plot themselves)
        from qcar.io.report import check_figure

        check_figure(args.plot, "--plot")
    for R in gains:   # (after every error: a refused command prints one line)
        plausible.check_gain(R, "--gain")
    plausible.check_controllers(ctrls)
    for c in ctrls:
        try:
            U.check_friction_test(spec, c)
        except ValueError as exc:
            raise UsageError(f"--friction absstab --controller {c.spec}: {exc}") from None
    if args.scheduler:
        if len(gains) != 1 or ctrls:
            raise UsageError("--scheduler splits the mass range of one --gain R analysis; give exactly one --gain")
        return _run_split(args, p, spec, gains[0])
    if args.rp:
        return _run_rp(args, p, spec, gains, ctrls)
    # The plot and the JSON show the upper bound at every frequency, so both carry the fully
    # optimised one everywhere (the same curve: a cheaper screened bound away from the peak is valid
    # but looser, and two "upper bounds" of one frequency would contradict each other); the printed
    # verdict needs the peak only, so frequencies below it keep a cheaper, looser bound (mu_sweep's
    # prescreen ladder: the same peak bounds).
    sweep_kw = dict(screen_maxiter=None) if args.plot or args.json else dict(prescreen=True)
    with_bar = _Progress(args.json)
    plant = U.plant_lfr(p, spec) if gains else None  # serves every gain
    results = []
    for R in gains:
        a = with_bar(f"mu, R = {R:g}, {spec.lfr} LFR",
                     lambda bar: U.analyse_gain(p, spec, R, args.freqs, plant=plant, progress=bar,
                                                friction_progress=_note, **sweep_kw))
        results.append((a.summary(gain=R), a))
    Ts = 1e-3
    for c in ctrls:
        a = with_bar(f"mu, {c.spec} at Ts = {Ts:g} s, {spec.lfr} LFR",
                     lambda bar: U.analyse_controller(p, spec, c, Ts=Ts, freqs=args.freqs, progress=bar,
                                                      friction_progress=_note, **sweep_kw))
        results.append((a.summary(gain=getattr(c, "R", None), controller=c.spec, Ts=Ts), a))
    if args.plot:
        from qcar.io.report import plot_mu_bounds

        m_range = results[0][0]["mass_range"]
        plot_mu_bounds([(_label(o), a.omega, a.upper, a.lower) for o, a in results], args.plot,
                       title=f"m_C in [{m_range[0]:g}, {m_range[1]:g}] kg, {spec.lfr} LFR",
                       nyquist=math.pi / Ts if ctrls else None)
        print(f"wrote {args.plot}", file=sys.stderr if args.json else sys.stdout)   # (stdout: the JSON)
    if args.json:   # a list, one object per analysis, however many there are
        print(json.dumps([dict(o, **_curves(a, finite_list)) for o, a in results], indent=2))
    else:
        for o, _ in results:
            _print(o)
    if args.check and not all(o["robustly_stable"] for o, _ in results):
        return EXIT_CHECK_FAILED
    return 0


def _run_split(args, p, spec, R) -> int:
    """--scheduler: the mass range in sub-ranges, one Dask task each (qcar.campaign.mu_split)."""
    from qcar.campaign.mu_split import analyse_split

    if args.plot:
        raise UsageError("--plot needs the whole range in one analysis; drop --scheduler to plot")
    n = args.split or args.workers
    if not (isinstance(n, int) and 1 <= n <= 64):
        raise UsageError(f"--split {n!r}: need 1..64 sub-ranges")

    def started(link):
        if not args.json:
            print(f"qcar mu: {n} mass sub-ranges on Dask ({link})", file=sys.stderr, flush=True)

    out = analyse_split(p, spec, R, n, args.freqs, args.scheduler, args.workers, on_start=started)
    if args.json:
        print(json.dumps([out], indent=2))   # (the shape of every qcar mu --json: a list of analyses)
        return 0
    verdict = "robustly stable" if out["robustly_stable"] else "NOT robustly stable"
    print(f"R = {R:g} N s/m, m_C in [{out['mass_range'][0]:g}, {out['mass_range'][1]:g}] kg in {n} sub-ranges, "
          f"{spec.lfr} LFR -> {verdict}")
    for s in out["sub_ranges"]:
        mu = "inf" if s["mu_upper_peak"] is None else f"{s['mu_upper_peak']:.4f}"
        low = "inf" if s["mu_lower_peak"] is None else f"{s['mu_lower_peak']:.4f}"
        print(f"  [{s['mass_range'][0]:7.2f}, {s['mass_range'][1]:7.2f}] kg: mu upper {mu}, lower {low} -> "
              f"{'RS' if s['robustly_stable'] else 'not RS'}")
    return 0


def _run_rp(args, p, spec, gains, ctrls) -> int:
    """--rp: every controller must be a qcar synth file (no --gain, --plot, --scheduler)."""
    import qcar
    from qcar.synthesis import analyse_rp

    if gains or not ctrls:
        raise UsageError("--rp analyses a qcar synth controller file (--controller CTRL.toml) with the weights "
                         "of its [provenance]; a velocity gain has no design weights")
    for c in ctrls:
        if not isinstance(c, qcar.controllers.DiscreteStateSpace):
            raise UsageError(f"--rp --controller {c.spec}: needs a state-space CTRL.toml written by qcar synth")
    if args.plot:
        raise UsageError("--rp has no --plot (qcar synth --plot draws RS and RP of a new design)")
    # robust performance is the design's question, asked on the model it was designed on: analyse_rp
    # takes the friction model from the file's provenance (its output's friction entry says which)
    with_bar = _Progress(args.json)
    results = [with_bar(f"RS and RP mu, {c.spec} at Ts = {c.Ts:g} s",
                        lambda bar: analyse_rp(p, spec, c, args.freqs, progress=bar))
               for c in ctrls]
    if args.json:
        print(json.dumps(results, indent=2))   # (the shape of every qcar mu --json: a list of analyses)
    else:
        for o in results:
            rs, rp = o["mu_upper_peak"], o["rp_mu_upper_peak"]

            def show(v):
                return "inf" if v is None else f"{v:.4f}"

            print(f"{o['controller']} (sampled at Ts = {o['Ts']:g} s), m_C in [{o['mass_range'][0]:g}, "
                  f"{o['mass_range'][1]:g}] kg, {o['lfr']} LFR, weights {o['weights_file']} (SHA-256 verified)")
            print(f"  robust stability:   mu upper peak {show(rs)}, lower {show(o['mu_lower_peak'])} -> "
                  f"{'robustly stable' if o['robustly_stable'] else 'NOT robustly stable'}")
            print(f"  robust performance: mu upper peak {show(rp)}, lower {show(o['rp_mu_lower_peak'])} -> "
                  f"{'performance met for all admissible uncertainty' if o['robust_performance'] else 'NOT met'}")
    if args.check and not all(o["robustly_stable"] and o["robust_performance"] for o in results):
        return EXIT_CHECK_FAILED
    return 0


# Why the lower bound is null at most frequencies (--json's mu_lower_computed): a lower bound of
# real mu costs far more than the upper bound, and the verdict needs it at the peak only.
_LOWER_AT_PEAKS = ("at the upper bound's largest local maxima and at up to 8 grid points within 10 % of each "
                  "whose upper bound exceeds the best lower bound found (null elsewhere: the verdict needs the "
                  "lower bound at the peak only, and a real-mu lower bound costs far more than the upper bound)")
_LOWER_BY_SEARCH = ("nowhere on the grid (null): with a few real parameters the peak lower bound is the "
                   "destabilising point found by a search over the parameter box (mu_lower_peak)")
_LOWER_UNSTABLE = "nowhere (null): the nominal closed loop is unstable, so mu is infinite at every frequency"


def _curves(a, finite_list) -> dict:
    """The --json curves of one analysis: the grid, the fully optimised upper bound at every
    frequency (the curve --plot draws), the lower bound where it was computed, and where that is."""
    lower = finite_list(a.lower)
    n = sum(v is not None for v in lower)
    where = (_LOWER_UNSTABLE if not a.result.nominally_stable else _LOWER_AT_PEAKS if n else _LOWER_BY_SEARCH)
    return dict(frequency_rad_s=a.omega.tolist(), mu_upper=finite_list(a.upper), mu_lower=lower,
                mu_lower_computed=where, n_mu_lower=n)


def _label(o) -> str:
    return f"{o['controller']} (sampled at Ts = {o['Ts']:g} s)" if "controller" in o else f"R = {o['gain']:g} N s/m"


def _print(o) -> None:
    verdict = "robustly stable" if o["robustly_stable"] else "NOT robustly stable"
    print(f"{_label(o)}, m_C in [{o['mass_range'][0]:g}, {o['mass_range'][1]:g}] kg, "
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
    # robstab's destabilising point is the specified uncertainty scaled by 1/mu: the point at the
    # margin, outside the range when mu < 1; say which.
    where = "inside" if o["mass_range"][0] <= w["m_C"] <= o["mass_range"][1] else "outside"
    print(f"  destabilising point at the margin (uncertainty scaled by 1/mu, {where} the range): "
          f"m_C = {w['m_C']:.1f} kg (delta_TP = {w['delta_TP']:+.3f}), c_C0 = {w['c_C0']:.0f} N/m, "
          f"d_C0 = {w['d_C0']:.0f} N s/m")
    print(f"  strut at that point: delta_c = {w['delta_c']:+.3f}, delta_d = {w['delta_d']:+.3f} (normalised: "
          "+-1 is the specified uncertainty)")
    if "locked_strut" in o:
        lk = o["locked_strut"]
        print(f"  friction screening: added strut damping 0..{o['friction_d_add_max']:.4g} N s/m (delta_f = "
              f"{w['delta_f']:+.3f} at that point: d_add = {w['d_add']:.4g} N s/m); locked strut "
              f"{'stable' if lk['stable'] else 'NOT stable'} (rig max Re {lk['rig_max_real_part']:.3g} 1/s, "
              f"controller spectral radius {lk['controller_spectral_radius']:.6g})")
        print(f"  (the map's end bounds mu below by {o['friction_mu_floor']:.4f} for every controller: with the "
              "screening, mu < 1 is the verdict; --friction off gives the margin of the paper's uncertainty)")
    else:
        print("  friction: none (the seed paper's friction-free model)")
    ft = o.get("friction_test")
    if ft is not None and "not_run" in ft:
        print(f"  friction test (absolute stability): not run ({ft['not_run']})")
    elif ft is not None and "covered_kg" in ft:
        lo, hi = ft["covered_kg"]
        print(f"  friction test: {ft['test']}: {'passed' if ft['stable'] else 'FAILED'} ({lo:g}:{hi:g} kg, "
              f"worst |S| {_num(ft['fdi_level'])}, loop's robust-stability margin {_num(ft['stability_margin'])}"
              f"{'; ' + ft['reason'] if ft['reason'] else ''}; {ft['proves']}; {ft['seconds']:.1f} s)")
    elif ft is not None:
        masses = ", ".join(f"{m['m_C']:g} kg {'passed' if m['stable'] else 'FAILED'}" for m in ft["masses"])
        print(f"  friction test: {ft['test']}: {'passed' if ft['stable'] else 'FAILED'} ({masses}; "
              f"{ft['proves']}; {ft['seconds']:.1f} s)")


def _num(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.4g}"

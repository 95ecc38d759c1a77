"""Robust-stability analyses of the rig over a payload range, as library calls taking an
UncertaintySpec: a velocity-feedback gain on the paper's continuous loop (``analyse_gain``,
``analyse``), any controller on the sampled-data loop (``analyse_controller``), and the gridded
cross-check at fixed masses (``gridded_analysis``). The result (MuAnalysis) carries the worst case
in engineering units (kg, N/m, N s/m) beside the normalised deltas, and ``summary()`` is what
qcar mu prints and writes as JSON.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qcar.io.jsonvalues import finite_or_none
from qcar.plant.linear import jacobian
from qcar.plant.params import Params, ParamsError
from qcar.robust import robstab

from .friction import locked_mode, strut_lever
from .lfr import PlantLFR, plant_lfr, point_lfr
from .loops import DEFAULT_OMEGA, continuous_omega, controller_plant, discrete_closed_loop, discrete_omega, rs_setup
from .spec import DACT, DC, DD, FR, TP, UncertaintySpec, mass_of, mean_rates

__all__ = ["MuAnalysis", "worst_parameters", "check_friction_test", "friction_problems", "analyse", "analyse_gain", "analyse_controller", "mu_analysis",
           "gridded_analysis", "WORST_UNITS", "SAMPLED_DATA_LOOP_TEXT"]

# The worst case's values: the normalised deltas and the engineering values they stand for.
WORST_UNITS = {"delta_TP": "1", "m_C": "kg", "delta_c": "1", "delta_d": "1", "c_C0": "N/m", "d_C0": "N s/m",
               "delta_f": "1", "d_add": "N s/m"}
SAMPLED_DATA_LOOP_TEXT = "sampled-data: ZOH, one-sample compute delay, unit circle"


@dataclass
class MuAnalysis:
    """Result of a robust-stability analysis over the mass range."""

    mu_upper_peak: float
    mu_lower_peak: float
    critical_frequency: float   # rad/s of the lower bound's peak
    worst: dict                 # {"m_C": kg, "c_C0": N/m, "d_C0": N s/m, "delta_TP": ..}
    sizes: dict                 # Delta channels per atom
    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    result: object = field(repr=False, default=None)
    spec: UncertaintySpec | None = field(repr=False, default=None)
    lfr: str = ""                   # the plant LFR's kind (paper, reduced, point ...)
    fit_max_rel_error: float = 0.0  # the plant LFR's largest fit error (relative)
    locked: object = None           # the friction screening's locked-strut mode (LockedMode), or None
    friction_d_max: float | None = None   # the screening's largest added damping [N s/m]
    friction_rho: float | None = None     # its map's rho: mu >= rho for every gain (the map's end)
    friction_test: object = None    # the absolute-stability test (GriddedTest or friction_cover.CoveredTest), when run

    @property
    def lfr_size(self) -> int:
        return sum(self.sizes.values())

    @property
    def robustly_stable(self) -> bool:
        """mu < 1 and, with the friction screening, the locked strut stable too (and, when the spec
        asks for it, the friction's absolute-stability test passed)."""
        test_ok = self.spec is None or self.spec.friction_test == "none" or (
            self.friction_test is not None and self.friction_test.stable)
        return bool(self.mu_upper_peak < 1 and (self.locked is None or self.locked.stable) and test_ok)

    def summary(self, gain=None, controller=None, Ts: float | None = None) -> dict:
        """What qcar mu reports (its --json object without the curves): the verdict, the peaks,
        the margin, the critical frequency and the worst case (normalised and in WORST_UNITS).
        ``controller``/``Ts``: the sampled-data analysis of that controller."""
        fin, spec = finite_or_none, self.spec
        out = dict(gain=gain, mass_range=list(spec.m_range), param_unc=spec.eta_c, input_unc=spec.input_unc,
                   lfr=self.lfr, mu_upper_peak=fin(self.mu_upper_peak), mu_lower_peak=fin(self.mu_lower_peak),
                   robustly_stable=self.robustly_stable,
                   margin=fin(1 / self.mu_upper_peak) if self.mu_upper_peak > 0 else None,
                   critical_frequency=fin(self.critical_frequency),
                   critical_frequency_hz=fin(self.critical_frequency / (2 * math.pi)),
                   worst=self.worst, lfr_size=self.lfr_size, lfr_blocks=self.sizes,
                   fit_max_rel_error=self.fit_max_rel_error, nominally_stable=bool(self.result.nominally_stable),
                   n_frequencies=int(len(self.omega)), guarantee=getattr(self.result, "guarantee", "grid points only"),
                   worst_units=dict(WORST_UNITS))
        out["friction"] = spec.friction_name()
        if spec.friction_test != "none":
            out["friction_test"] = (self.friction_test.summary() if self.friction_test is not None else
                                    {"stable": False, "not_run": "mu >= 1 or the locked strut unstable: refused without it"})
        if self.locked is not None:
            out["locked_strut"] = self.locked.summary()
            out["friction_d_add_max"] = self.friction_d_max
            out["friction_mu_floor"] = self.friction_rho
        if controller is not None:
            out.update(controller=controller, Ts=Ts, loop=SAMPLED_DATA_LOOP_TEXT)
        return out

    def _repr_html_(self) -> str:
        """A notebook's view: the verdict, the peaks, the worst case in engineering units and the
        μ bounds over frequency (inline SVG)."""
        from qcar.io import html

        spec = self.spec
        verdict = "robustly stable" if self.robustly_stable else "NOT robustly stable"
        about = [("μ upper peak", html.num(self.mu_upper_peak)), ("μ lower peak", html.num(self.mu_lower_peak)),
                 ("critical frequency", html.num(self.critical_frequency, unit="rad/s")),
                 ("guarantee", getattr(self.result, "guarantee", "grid points only"))]
        if spec is not None:
            about[:0] = [("payload", f"{spec.m_range[0]:g}–{spec.m_range[1]:g} kg"),
                         ("strut uncertainty", f"±{100 * spec.eta_c:g} %"), ("input uncertainty", html.num(spec.input_unc)),
                         ("LFR", f"{self.lfr} ({self.lfr_size} Δ channels)")]
        worst = html.table([[k, v, WORST_UNITS.get(k, "")] for k, v in self.worst.items()],
                           header=["worst case", "value", "unit"])
        w = np.asarray(self.omega, float)
        plot = ""
        if len(w) and np.all(np.isfinite(self.upper)):
            plot = html.line_svg(w, [("upper bound", np.asarray(self.upper, float), "-"),
                                     ("lower bound", np.asarray(self.lower, float), "--.")],
                                 "ω [rad/s]", "μ", logx=True, hline=1.0)
        return html.card("MuAnalysis", html.badge(verdict, self.robustly_stable), html.fields(about), worst, plot)


def worst_parameters(p: Params, spec: UncertaintySpec, destab: dict, fmap=None) -> dict:
    """Engineering values of robstab's destabilising normalised deltas (``fmap``: the friction
    screening's map, when the plant has its channel)."""
    d_tp = destab.get(TP, 0.0)
    m = float(mass_of(spec, d_tp))
    c, d = mean_rates(p, spec, m, jacobian(p, min(max(m, spec.m_range[0]), spec.m_range[1])))
    out = {"delta_TP": float(d_tp), "m_C": m, "delta_c": float(destab.get(DC, 0.0)),
           "delta_d": float(destab.get(DD, 0.0))}
    out["c_C0"] = c * (1 + spec.eta_c * out["delta_c"])
    out["d_C0"] = d * (1 + spec.eta_d * out["delta_d"])
    if fmap is not None:   # the added damping at that point (beyond its range when |delta_f| > 1)
        df = float(destab.get(FR, -1.0))
        out["delta_f"] = df
        out["d_add"] = float(fmap.value(df, lever=strut_lever(p, min(max(m, spec.m_range[0]), spec.m_range[1]))))
    return out


def analyse(p: Params, spec: UncertaintySpec, R, kind: str | None = None, omega=None,
            plant: PlantLFR | None = None, Ts: float = 1e-3, pade_order: int = 1, fixed=(), progress=None,
            friction_progress=None, **sweep_kw) -> MuAnalysis:
    """Robust stability of F_act = R z_C_dot over spec.m_range with the trim-point LFR
    (kind "paper" or "reduced"; None: the spec's); ``fixed`` names atoms held in range (skew
    mu); sweep_kw go to qcar.robust.mu_sweep (e.g. refine_rounds).  The result's destabilizing
    values are the parameters' (delta_TP, delta_c, delta_d: worst_parameters), not Delta_act's
    all-pass. ``friction_progress(text)``: told of the friction test's masses (spec.friction_test)."""
    spec = spec.with_lfr(kind).check(p)
    plant = plant or plant_lfr(p, spec)
    cl = rs_setup(p, plant, spec, R, Ts=Ts, pade_order=pade_order)
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, float)
    res = robstab(cl, omega, fixed=fixed, progress=progress, dynamic_values=False, **sweep_kw)
    return mu_analysis(p, spec, plant, omega, res, gain=R, progress=friction_progress, Ts=Ts)


def check_friction_test(spec: UncertaintySpec, ctrl=None) -> None:
    """ParamsError unless the spec's friction test can judge the controller ``ctrl`` (None: a gain)."""
    from qcar.plant.controllers import VelocityFeedback

    if spec.friction_test != "none" and not (ctrl is None or isinstance(ctrl, VelocityFeedback)):
        raise ParamsError(f"friction test {spec.friction_test!r}: the absolute-stability test covers velocity "
                          f"feedback (velocity:R) only, not {getattr(ctrl, 'spec', ctrl)!r}; use the screening")


def _friction_test(p, spec, gain, progress, Ts: float):
    """The spec's friction test of the gain in the loop sampled at Ts: proved over the range, or
    gridded at its masses."""
    if spec.friction_test == "zames-falb-covered":
        from .friction_cover import covered_test

        return covered_test(p, spec, float(gain), Ts=Ts, progress=progress)
    from .friction_absstab import gridded_test

    return gridded_test(p, spec.m_range, float(gain), progress=progress, Ts=Ts)


def friction_problems(p: Params, spec: UncertaintySpec, ctrl, stored=None, Ts: float = 1e-3) -> list[str]:
    """What fails of the friction model's checks besides μ (the certificate's verification): the
    locked strut's mode, re-done, and, when the spec names it, the absolute-stability test.
    ``stored``: the covered test's proof as (multiplier, frequency-condition cover, robstab
    result), checked by friction_cover.check_covered with no LMI; None: the test run again (its
    LMIs solved and numpy-verified). ``Ts``: the loop's sample time (the claims'). [] when all hold
    or there is no friction."""
    if stored is not None and spec.friction_test != "zames-falb-covered":
        return [f"a proof of the covered friction test is stored, but the claims name the friction "
                f"model {spec.friction_name()!r}"]
    if not spec.friction:
        return []
    locked = locked_mode(p, spec, ctrl)
    if not locked.stable:
        return [f"the locked strut's mode is not stable for this rig and controller ({locked.summary()})"]
    if spec.friction_test != "none":
        try:
            check_friction_test(spec, ctrl)
        except ParamsError as exc:
            return [str(exc)]
        if stored is not None:
            return _stored_problems(p, spec, ctrl.R, stored, Ts)
        test = _friction_test(p, spec, ctrl.R, None, Ts)
        if not test.stable and hasattr(test, "verdicts"):
            bad = next(v for v in test.verdicts if not v.stable)
            return [f"the friction's absolute-stability test fails at m_C = {bad.m_C:g} kg ({bad.result.reason})"]
        if not test.stable:
            return [f"the friction's absolute-stability test over {spec.m_range[0]:g}:{spec.m_range[1]:g} kg "
                    f"fails ({test.reason})"]
    return []


def _stored_problems(p, spec, R, stored, Ts: float) -> list[str]:
    """The stored covered test's proof checked on the loop rebuilt from the rig and the spec."""
    from .friction_cover import check_covered

    try:
        bad = check_covered(p, spec, float(R), *stored, Ts=Ts)
    except (ValueError, np.linalg.LinAlgError) as exc:     # (a cover whose arrays do not fit the loop)
        bad = [f"the stored proof does not fit the friction loop ({exc})"]
    if not bad:
        return []
    more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
    return [f"the stored proof of the friction's absolute-stability test over {spec.m_range[0]:g}:"
            f"{spec.m_range[1]:g} kg does not hold: {bad[0]}{more}"]


def mu_analysis(p, spec, plant, omega, res, ctrl=None, gain=None, progress=None, Ts: float = 1e-3) -> MuAnalysis:
    """The MuAnalysis (μ peaks, worst parameters in engineering units) of robstab's result; with
    the friction screening also the locked strut's mode of the controller ``ctrl`` (None: a
    static gain) and, when the spec asks for it and μ < 1, the friction's absolute-stability
    test of the gain ``gain`` (``progress(text)``: told of each mass's LMI)."""
    sw = res.sweep
    sizes = {**plant.sizes, **_act_sizes(spec)}
    about = dict(spec=spec, lfr=plant.kind, fit_max_rel_error=max((r["max_rel"] for r in plant.report), default=0.0))
    fm = plant.friction
    if fm is not None:
        about.update(locked=locked_mode(p, spec, ctrl), friction_d_max=fm.d_max, friction_rho=fm.rho)
    if sw is None:  # nominally unstable: mu is infinite at delta = 0
        return MuAnalysis(math.inf, math.inf, math.nan, worst_parameters(p, spec, {}, fm), sizes, omega,
                          np.full(len(omega), np.inf), np.full(len(omega), np.inf), res, **about)
    out = MuAnalysis(1 / res.lower if res.lower > 0 else math.inf, 1 / res.upper if res.upper > 0 else 0.0,
                     res.critical_frequency, worst_parameters(p, spec, res.destabilizing, fm), sizes, sw.omega,
                     sw.upper, sw.lower, res, **about)
    if spec.friction_test != "none" and out.mu_upper_peak < 1 and out.locked is not None and out.locked.stable:
        R = gain if gain is not None else getattr(ctrl, "R", None)
        out.friction_test = _friction_test(p, spec, R, progress, Ts)
    return out


def _act_sizes(spec):
    return {DACT: 1} if spec.input_unc > 0 else {}


def gridded_analysis(p: Params, spec: UncertaintySpec, R, masses, omega=None, Ts: float = 1e-3,
                     pade_order: int = 1, **sweep_kw) -> list[tuple[float, MuAnalysis]]:
    """The same analysis at fixed masses [kg] with the exact linearisation (no delta_TP)."""
    out = []
    for m in masses:
        plant = point_lfr(p, spec, m)
        if not plant.sys.occ and spec.input_unc == 0:
            raise ParamsError("gridded analysis needs some uncertainty (param or input)")
        out.append((float(m), analyse(p, spec, R, plant=plant, omega=omega, Ts=Ts, pade_order=pade_order, **sweep_kw)))
    return out


def analyse_controller(p: Params, spec: UncertaintySpec, ctrl, kind: str | None = None, omega=None,
                       plant: PlantLFR | None = None, Ts: float = 1e-3, pade_order: int = 1,
                       order: int | None = None, fixed=(), progress=None, freqs: int | None = None,
                       friction_progress=None, **sweep_kw) -> MuAnalysis:
    """Robust stability of any qcar.controllers controller (velocity feedback, a state-space
    file, passive) on the sampled-data loop over spec.m_range; robstab on the unit circle.
    kind, order: the LFR's (None: the spec's); ``freqs``: that many frequencies from 1 rad/s to
    just below Nyquist (discrete_omega) unless ``omega`` is given."""
    spec = spec.with_lfr(kind, order).check(p)
    check_friction_test(spec, ctrl)
    plant = plant or controller_plant(p, spec, ctrl, Ts=Ts)
    if omega is None and freqs is not None:
        omega = discrete_omega(Ts, freqs)
    cl = discrete_closed_loop(p, plant, spec, ctrl, Ts, pade_order)
    omega = discrete_omega(Ts) if omega is None else np.asarray(omega, float)
    res = robstab(cl, omega, fixed=fixed, progress=progress, **sweep_kw)
    return mu_analysis(p, spec, plant, omega, res, ctrl, progress=friction_progress, Ts=Ts)


def analyse_gain(p: Params, spec: UncertaintySpec, R: float, freqs: int = 220, plant: PlantLFR | None = None,
                 progress=None, friction_progress=None, **sweep_kw) -> MuAnalysis:
    """Robust stability of the velocity feedback F_act = R z_C_dot as the paper analyses it (the
    digital loop as a 1.5 Ts Pade delay) on ``freqs`` log-spaced frequencies over OMEGA_RANGE
    (refined around the peaks). ``plant``: the spec's plant LFR if already built (it does not
    depend on R)."""
    return analyse(p, spec, R, plant=plant, omega=continuous_omega(freqs), progress=progress,
                   friction_progress=friction_progress, **sweep_kw)

"""The whole synthesis of a rig controller: generalised plant -> K (H-infinity or D-K) ->
order reduction -> Tustin at Ts -> the sampled-data RS/RP check -> controller file."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qcar import uncertainty as U
from qcar.plant.params import Params

from .dk import DKIteration, cover_mu, musyn
from .export import discrete_mu, discretise, reduce_controller, write_controller
from .rig import DEFAULT_MEASUREMENTS, rig_plant
from .weights import Weights

__all__ = ["SynthResult", "synthesise", "check_controller", "OMEGA", "Design", "load_design", "analyse_rp",
           "RP_LOOP_TEXT", "design_friction"]

OMEGA = np.geomspace(0.1, 1e4, 80)  # rad/s: the D step's grid (the H-infinity norm sees beyond it)


@dataclass
class SynthResult:
    method: str
    iterations: list               # DKIteration per K step
    best: DKIteration
    K: object                      # continuous controller (reduced)
    Kd: object                     # discrete controller at Ts
    order: int
    full_order: int
    mu_reduced: float              # synthesis-structure mu upper peak with the reduced K
    peak_frequency: float          # rad/s of the best iterate's mu peak (Tustin pre-warp)
    plant: object = field(repr=False, default=None)
    check: object = None           # DiscreteMu of the exported discrete controller
    skew: bool = False             # skew-mu synthesis (delta_TP held in [-1, 1]): mu values are skew mu
    locked: object = None          # the friction screening's locked-strut mode of Kd (LockedMode), or None

    def _repr_html_(self) -> str:
        """A notebook's view: the iterations, the controller's order and its RS/RP μ on the
        sampled-data loop."""
        from qcar.io import html

        its = html.table([[k + 1, it.gamma, it.mu_upper, it.d_order, it.k_order, it.seconds]
                          for k, it in enumerate(self.iterations)],
                         header=["iteration", "γ", "μ upper", "D order", "K order", "time [s]"])
        about = [("method", self.method + (" (skew μ)" if self.skew else "")),
                 ("best μ (synthesis structure)", html.num(self.best.mu_upper)),
                 ("controller order", f"{self.full_order} → {self.order} (μ {self.mu_reduced:.4g})"),
                 ("Tustin pre-warp", html.num(self.peak_frequency, unit="rad/s"))]
        parts = [html.fields(about), its]
        c = self.check
        if c is not None:
            ok = bool(c.rs_upper < 1)
            parts.insert(0, html.badge(f"sampled-data loop: RS μ {c.rs_upper:.4g}, RP μ {c.rp_upper:.4g}", ok))
        return html.card("SynthResult", *parts)


def synthesise(p: Params, spec: U.UncertaintySpec, weights: Weights, *, method: str = "dk", iterations: int = 5,
               order: int | None = None, kind: str = "reduced", measurements=DEFAULT_MEASUREMENTS,
               Ts: float = 1e-3, max_d_order: int = 2, progress=None, check: bool = True,
               check_progress=None, check_freqs: int = 200, skew: bool = False) -> SynthResult:
    """Synthesise, reduce, discretise and (check=True) certify on the sampled-data loop.
    method: "hinf" (one K step), "dk" (D-K on the complex cover) or "dgk" (D-G-K, mixed mu; its
    D fits go up to order 4: the Moebius-transformed scaled plant is more sensitive to their error).
    skew: skew-mu synthesis, delta_TP (the payload) held in [-1, 1] while the others scale."""
    rp = rig_plant(p, spec, weights, measurements, kind=kind, Ts=Ts)
    fixed = skew_flags(rp) if skew else None
    real = real_flags(rp) if method == "dgk" else None
    res = musyn(rp.P, rp.blocks, rp.ny, 1, OMEGA, iterations=1 if method == "hinf" else iterations,
                       max_order=max_d_order if real is None else max(max_d_order, 4), start="nominal",
                       progress=progress, fixed=fixed, real=real)
    best = res.best

    def mu_of(Ms):
        return float(np.max(cover_mu(Ms, rp.blocks, fixed, real)))

    K, n, mu_r = reduce_controller(rp.P, rp.ny, 1, best.K, OMEGA, mu_of, order=order, full=best.mu_upper)
    if rp.washout is not None:  # the exported controller contains the plant's wash-out (rig.py)
        K = K * rp.washout
        n = K.nstates
    peak_w = float(OMEGA[int(np.argmax(best.mu))])
    Kd = discretise(K, Ts, peak_w)
    out = SynthResult(method, res.iterations, best, K, Kd, n, best.K.nstates, mu_r, peak_w, rp, skew=skew)
    if spec.friction:  # the screening's other half: while the strut sticks the controller runs open loop
        out.locked = U.locked_mode(p, spec, Kd)
    if check:
        out.check = check_controller(p, spec, weights, rp.measurements, Kd, Ts, kind=kind, m_design=rp.m_design,
                                     n_freqs=check_freqs, progress=check_progress,
                                     fixed=(SKEW_FIXED,) if skew else ())
    return out


SKEW_FIXED = "delta_TP"  # the trim-point (payload) parameter: held in its range by --skew


def skew_flags(rp) -> list:
    """One flag per D-step block of the rig plant (rig_plant splits a repeated scalar into
    scalars): True for the delta_TP channels."""
    flags = []
    for (r, c), name in zip(np.asarray(rp.blk), rp.names):
        flags += [name == SKEW_FIXED] * (abs(int(r)) if c == 0 else 1)
    if len(flags) != len(rp.blocks) - 1 or not any(flags):
        raise ValueError(f"the rig plant has no {SKEW_FIXED} channels to hold fixed (blocks {rp.names})")
    return flags


def real_flags(rp) -> list:
    """One flag per D-step block of the rig plant: True for the real parameters' channels (each
    channel of a repeated real scalar its own real scalar: a cover of the repeated one)."""
    flags = []
    for r, c in np.asarray(rp.blk):
        flags += [bool(r < 0)] * abs(int(r)) if c == 0 else [False]
    return flags


def check_controller(p: Params, spec: U.UncertaintySpec, weights: Weights, measurements, Kd, Ts: float, *,
                     kind: str = "reduced", m_design: float | None = None, n_freqs: int = 200, omega=None,
                     progress=None, fixed=()):
    """RS and RP mu (DiscreteMu) of the discrete controller Kd (inputs = ``measurements``, the
    synthesis's order) on the sampled-data loop of the weighted rig plant.  One function for
    qcar synth's check of the exported controller and ``qcar mu --rp``."""
    # (no loop-delay Pade: the sampled-data loop models hold and compute delay exactly; no
    # wash-out: the exported controller contains it)
    ol = rig_plant(p, spec, weights, measurements, kind=kind, Ts=Ts, m_design=m_design, loop_delay=False,
                   washout=False).open_loop
    omega = U.discrete_omega(Ts, n_freqs) if omega is None else omega
    return discrete_mu(ol, len(measurements), Kd, Ts, omega, progress=progress, fixed=fixed)


def provenance(result: SynthResult, spec: U.UncertaintySpec, weights: Weights, kind: str) -> dict:
    import qcar

    prov = {"qcar_version": qcar.__version__, "method": result.method, "weights_file": weights.source,
            "weights_sha256": weights.digest, "mass_range": [float(v) for v in spec.m_range],
            "m_design": float(result.plant.m_design), "param_unc": float(spec.eta_c),
            "input_unc": float(spec.input_unc), "lfr": kind, "skew": bool(result.skew), "order": int(result.order),
            "full_order": int(result.full_order), "discretisation": "tustin",
            "prewarp_rad_s": result.peak_frequency,
            "friction": U.FRICTION_CLAIMS[bool(spec.friction)],
            "mu_synthesis_upper": float(result.best.mu_upper),
            "gamma": [float(it.gamma) for it in result.iterations],
            "mu_iterations": [float(it.mu_upper) for it in result.iterations]}
    if result.locked is not None:
        prov.update(locked_strut_stable=bool(result.locked.stable),
                    controller_spectral_radius=float(result.locked.controller_radius))
    c = result.check
    if c is not None:
        prov.update(mu_rs_upper=_fin(c.rs_upper), mu_rs_lower=_fin(c.rs_lower), mu_rp_upper=_fin(c.rp_upper),
                    mu_rp_lower=_fin(c.rp_lower))
        if not math.isnan(c.skew_rp_upper):
            prov.update(skew_fixed=SKEW_FIXED, skew_mu_rp_upper=_fin(c.skew_rp_upper),
                        skew_mu_rp_lower=_fin(c.skew_rp_lower))
    return prov


def _fin(v):
    return float(v) if math.isfinite(v) else -1.0


def export(result: SynthResult, path, spec, weights, kind: str) -> None:
    write_controller(path, result.Kd, result.plant.measurements, result.plant.y_trim,
                     f"{result.method} synthesis, {spec.m_range[0]:g}-{spec.m_range[1]:g} kg, "
                     f"{100 * spec.eta_c:g} % strut, {100 * spec.input_unc:g} % input uncertainty"
                     f"{', strut friction screened' if spec.friction else ''}, order {result.order}",
                     provenance(result, spec, weights, kind))


@dataclass
class Design:
    """What a synthesised controller file says it was designed for ([provenance])."""
    weights: Weights
    measurements: list
    m_design: float
    provenance: dict


def load_design(path) -> Design:
    """The design of the controller file ``path``: its [provenance] table, the weights file it
    names (``rig/weights.toml`` is the rig's own, wherever qcar is installed; a relative path is
    tried from the working directory, then from the controller file's directory) and that file's
    SHA-256, which must equal the recorded one.  Errors (ValueError): one line naming the file."""
    import hashlib
    from pathlib import Path

    import tomllib

    from qcar.io.infiles import CONTROLLER, WEIGHTS, read_bytes, read_text
    from qcar.io.rigdata import rig_file

    from .weights import load_weights

    path = Path(path)
    text = read_text(path, CONTROLLER)
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: cannot read the controller file: {exc}") from None
    prov = data.get("provenance")
    if not isinstance(prov, dict) or not prov.get("weights_file") or not prov.get("weights_sha256"):
        raise ValueError(f"{path}: no [provenance] with weights_file and weights_sha256 (only a controller "
                         "written by qcar synth records the weights it was designed for)")
    name = str(prov["weights_file"])
    candidates = [rig_file("weights.toml")] if name == "rig/weights.toml" else \
        [Path(name)] if Path(name).is_absolute() else [Path(name), path.parent / name]
    wfile = next((c for c in candidates if c.is_file()), None)
    if wfile is None:
        raise ValueError(f"{path}: provenance weights_file {name!r} not found (tried {[str(c) for c in candidates]})")
    digest = hashlib.sha256(read_bytes(wfile, WEIGHTS, option="provenance weights_file")).hexdigest()
    if digest != prov["weights_sha256"]:
        raise ValueError(f"{path}: provenance weights_sha256 {prov['weights_sha256'][:12]}... but {wfile} has "
                         f"{digest[:12]}...: the weights changed since the design; restore them or re-run qcar synth")
    ctrl = data.get("controller", {})
    meas = list(ctrl.get("inputs", ("z_C_ddot", "phi", "z_C_dot")))
    return Design(load_weights(wfile), meas, float(prov.get("m_design", float("nan"))), prov)


RP_LOOP_TEXT = ("sampled-data: ZOH, one-sample compute delay, unit circle; RP with a full performance block on the "
                "weighted errors")


def design_friction(prov: dict, source) -> bool:
    """Whether the design covered the strut friction (the [provenance] friction entry; a file
    without it was designed on the friction-free model)."""
    name = prov.get("friction", U.FRICTION_CLAIMS[False])
    models = {v: k for k, v in U.FRICTION_CLAIMS.items()}
    if name not in models:
        raise ValueError(f"{source}: provenance friction = {name!r}: allowed are {', '.join(map(repr, models))}")
    return models[name]


def analyse_rp(p: Params, spec: U.UncertaintySpec, ctrl, freqs: int = 220, progress=None) -> dict:
    """RS and RP mu of a synthesised state-space controller (a qcar.controllers.DiscreteStateSpace
    loaded from a qcar synth file) on the sampled-data loop over ``spec``, with the weights of its
    [provenance] (check_controller: the same function as qcar synth's check), on the model it was
    designed on: with the strut friction's screening if its provenance says so, whatever
    ``spec.friction``. Returns the summary (qcar mu --json's keys plus the rp_ ones and friction)."""
    import control as ct

    from qcar.io.jsonvalues import finite_list
    from qcar.io.jsonvalues import finite_or_none as fin
    from qcar.plant.controllers import SENSOR_NAMES

    design = load_design(ctrl.source)
    spec = spec.replace(friction=design_friction(design.provenance, ctrl.source)).check(p)
    cols = [SENSOR_NAMES.index(m) for m in design.measurements]
    Kd = ct.ss(ctrl.A, ctrl.B[:, cols], ctrl.C, ctrl.D[:, cols], ctrl.Ts)
    m_design = design.m_design if math.isfinite(design.m_design) else None
    c = check_controller(p, spec, design.weights, design.measurements, Kd, ctrl.Ts, kind=spec.lfr,
                         m_design=m_design, n_freqs=freqs, progress=progress)
    w_rs, up_rs, lo_rs = c.rs_curve
    w_rp, up_rp, lo_rp = c.rp_curve

    def crit(w, up):
        return fin(float(w[int(np.argmax(up))])) if w is not None and len(up) else None

    return dict(controller=ctrl.spec, Ts=ctrl.Ts, mass_range=list(spec.m_range), param_unc=spec.eta_c,
                input_unc=spec.input_unc, lfr=spec.lfr, m_design=m_design,
                friction=U.FRICTION_CLAIMS[bool(spec.friction)],
                weights_file=design.provenance["weights_file"], weights_sha256=design.provenance["weights_sha256"],
                mu_upper_peak=fin(c.rs_upper), mu_lower_peak=fin(c.rs_lower), robustly_stable=bool(c.rs_upper < 1),
                critical_frequency=crit(w_rs, up_rs),
                rp_mu_upper_peak=fin(c.rp_upper), rp_mu_lower_peak=fin(c.rp_lower),
                robust_performance=bool(c.rp_upper < 1), rp_critical_frequency=crit(w_rp, up_rp),
                n_frequencies=int(freqs), frequency_rad_s=[float(v) for v in c.omega],
                mu_upper=finite_list(up_rs), mu_lower=finite_list(lo_rs),
                rp_frequency_rad_s=[float(v) for v in w_rp], rp_mu_upper=finite_list(up_rp),
                rp_mu_lower=finite_list(lo_rp), loop=RP_LOOP_TEXT)

"""A certificate's section: its claims, its verdict, the μ bounds over frequency with the
intervals its proof covers, and the worst case in engineering units.

The certificate stores the μ peaks and the proof (frequency intervals, each with the bound its
D-G scalings prove), not the curves. The curves and the worst case come from running the analysis
the claims describe again (the same calls as ``qcar certify``), on the rig whose digest the
claims name and, for a state-space controller, on the file whose digest they name; the stored
proof is re-checked on that loop as the gate checks it. Where that rig or controller is not at
hand the section shows the claims and the proved intervals only, and says why."""
from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from qcar.io import html

from .figures import new_figure
from .section import ReportError, Section

__all__ = ["section", "find_rig", "find_controller", "reanalyse", "proved_intervals"]


def section(path, rig=None) -> Section:
    """The section of the certificate at ``path``; ``rig``: a rig TOML to try first."""
    from qcar.certificate import CertificateError, load

    try:
        cert = load(path)
    except CertificateError as exc:
        raise ReportError(str(exc)) from None
    c = cert["claims"]
    res = c["result"]
    ok = bool(res["robustly_stable"])
    cc = c["controller"]
    peak = res["mu_upper_peak"]
    verdict = (f"{'robustly stable' if ok else 'NOT robustly stable'}: μ upper peak "
               f"{html.num(peak)} (claimed over the whole "
               f"{'frequency axis' if cc['kind'] == 'velocity' else 'unit circle'})")
    sec = Section("certificate", str(path), f"Certificate: {cc['spec']}", verdict, ok)
    sec.add(_claims_table(cert))
    params = find_rig(c, Path(path).parent, rig)
    ctrl = None
    if params is None:
        sec.note(f"the rig this certificate names ({c['rig']['source']}, sha256 "
                 f"{c['rig']['params_sha256'][:12]}…) is not at hand (give qcar report --rig RIG.toml): the "
                 "μ curves and the worst case need it; the claims and the proved intervals are shown")
    else:
        ctrl = find_controller(c, Path(path).parent)
        if ctrl is None:
            sec.note(f"the controller file {cc['spec']!r} with sha256 {cc.get('sha256', '')[:12]}… is not at hand: "
                     "the μ curves and the worst case need it; the claims and the proved intervals are shown")
    analysis = None
    if ctrl is not None:
        analysis = reanalyse(c, params, ctrl)
        sec.add(_proof_check(c, params, ctrl))
    sec.add(mu_figure(c, analysis))
    if analysis is not None:
        sec.add(_worst_table(analysis))
    return sec


def _claims_table(cert: dict) -> str:
    c = cert["claims"]
    u, an, sf, loop = c["uncertainty"], c["analysis"], c["safety"], c["loop"]
    now = datetime.now(timezone.utc)
    until = c.get("valid_until")
    expired = until is not None and datetime.fromisoformat(until) < now
    rows = [("controller", c["controller"]["spec"]),
            ("controller kind", c["controller"]["kind"] + (f" (sha256 {c['controller']['sha256'][:16]}…)"
                                                          if "sha256" in c["controller"] else "")),
            ("rig", f"{c['rig']['source']} (sha256 {c['rig']['params_sha256'][:16]}…)"),
            ("loop", f"{loop['model']}, Ts = {loop['Ts']:g} s"),
            ("payload m_C", f"{u['mass_range'][0]:g} – {u['mass_range'][1]:g} kg"),
            ("strut uncertainty (c_C0, d_C0)", f"±{100 * u['param_unc']:g} %"),
            ("actuator input uncertainty", html.num(u["input_unc"])),
            ("LFR", f"{u['lfr']} (order {u['order']})"),
            ("friction model", u.get("friction", "none")),
            ("frequency grid", f"{an['freqs']} points, {an['omega_range'][0]:g} – {an['omega_range'][1]:.4g} rad/s"),
            ("watchdog / sensor loss", f"{sf['watchdog_cycles']} / {sf['sensor_loss_cycles']} cycles"),
            ("stop ramp", f"{sf['ramp_rate_N_per_s']:g} N/s"),
            ("μ upper / lower peak", f"{html.num(c['result']['mu_upper_peak'])} / "
                                     f"{html.num(c['result']['mu_lower_peak'])}"),
            ("critical frequency", html.num(c["result"]["critical_frequency"], unit="rad/s")),
            ("created", c["created"]),
            ("valid until", (until or "the rig's maximum age") + (" (EXPIRED)" if expired else "")),
            ("signed by key", f"{cert['signature']['key_id']} ({cert['signature']['alg']}; the gate checks "
                              "the signature against its trusted keys, this report does not)"),
            ("tool", c["tool"])]
    return html.fields(rows, caption="Claims")


def find_rig(claims: dict, where: Path, rig=None):
    """The rig whose digest the claims name: ``rig``, the built-in test rig, or the claims' source
    file (from the working directory, then beside the certificate); None when none matches."""
    import qcar
    from qcar.certificate import rig_digest

    want = claims["rig"]["params_sha256"]
    source = claims["rig"]["source"]
    tries = [lambda: qcar.Params.from_toml(rig)] if rig else []
    tries.append(qcar.Params.testrig)
    for base in (Path.cwd(), where):
        candidate = base / source
        if candidate.is_file():
            tries.append(lambda c=candidate: qcar.Params.from_toml(c))
    for make in tries:
        try:
            p = make()
        except (OSError, ValueError):
            continue
        if rig_digest(p) == want:
            return p
    return None


def find_controller(claims: dict, where: Path):
    """The controller the claims name: the velocity gain, or the state-space file at the claims'
    spec (from the working directory, then beside the certificate) whose digest matches."""
    from qcar.certificate import controller_digest
    from qcar.plant.controllers import DiscreteStateSpace, VelocityFeedback, parse_controller_spec

    cc = claims["controller"]
    if cc["kind"] == "velocity":
        return VelocityFeedback(cc["gain"])
    for base in (Path.cwd(), where):
        candidate = base / cc["spec"]
        if not candidate.is_file():
            continue
        try:
            ctrl = parse_controller_spec(str(candidate))
        except (OSError, ValueError):
            continue
        if isinstance(ctrl, DiscreteStateSpace) and controller_digest(ctrl) == cc["sha256"]:
            return ctrl
    return None


def reanalyse(claims: dict, params, ctrl):
    """The MuAnalysis the claims describe: qcar certify's analysis (its loop, grid and LFR)."""
    from qcar import uncertainty as U
    from qcar.certificate import LOOP_DELAY, SAMPLED_DATA_LOOP
    from qcar.certificate.proof import claims_plant, claims_spec

    spec = claims_spec(params, claims["uncertainty"])
    Ts, freqs = claims["loop"]["Ts"], claims["analysis"]["freqs"]
    plant = claims_plant(params, ctrl, spec, Ts)
    if claims["controller"]["kind"] == "velocity":
        return U.analyse(params, spec, ctrl.R, plant=plant, omega=U.continuous_omega(freqs), Ts=Ts,
                         pade_order=LOOP_DELAY["pade_order"])
    return U.analyse_controller(params, spec, ctrl, plant=plant, omega=U.discrete_omega(Ts, freqs), Ts=Ts,
                                pade_order=SAMPLED_DATA_LOOP["physical_delay_pade_order"], dynamic_values=False)


def _proof_check(claims: dict, params, ctrl) -> str:
    """The gate's re-verification of the stored proof, as a line."""
    from qcar.certificate import CertificateError, verify_proof

    if claims.get("proof") is None:
        return "<p>No proof stored (μ is not claimed below 1).</p>"
    try:
        done = verify_proof(claims, params, ctrl)
    except CertificateError as exc:
        return f"<p>{html.badge('stored proof does NOT hold', False)} {html.esc(exc)}</p>"
    return (f"<p>{html.badge('stored proof re-verified', True)} the D-G scalings of its {done['n_intervals']} "
            f"frequency intervals prove μ ≤ {done['mu_upper']:.6g} on this rig and controller (no optimiser: "
            "the gate's check)</p>")


def proved_intervals(claims: dict) -> list[tuple[float, float, float]]:
    """(ω_lo, ω_hi, bound) [rad/s] of each interval of the stored proof (a discrete loop's
    intervals, stored in ν = tan(θ/2), as frequencies up to Nyquist); [] without a proof."""
    from qcar.certificate import CertificateError
    from qcar.certificate.proof import proof_coverage

    if claims.get("proof") is None:
        return []
    try:
        cov = proof_coverage(claims["proof"])
    except CertificateError as exc:
        raise ReportError(f"certificate proof: {exc}") from None
    out = []
    for iv in cov.intervals:
        lo, hi = float(iv.lo), float(iv.hi)
        if cov.dt > 0:
            lo, hi = (2 * math.atan(v) / cov.dt for v in (lo, hi))   # atan(inf) = pi/2: Nyquist
        out.append((lo, hi, float(iv.beta)))
    return out


def mu_figure(claims: dict, analysis=None):
    """μ upper and lower bounds over ω (when re-analysed) with each proved interval's bound."""
    lo_w, hi_w = claims["analysis"]["omega_range"]
    fig = new_figure("μ over frequency: bounds and the proof's intervals", "ω [rad/s]", "μ", logx=True)
    if analysis is not None:
        w = np.asarray(analysis.omega, float)
        fig.add_scatter(x=w, y=np.asarray(analysis.upper, float), mode="lines", name="μ upper bound",
                        line=dict(color="#1f77b4", width=2),
                        hovertemplate="ω %{x:.4g} rad/s<br>μ upper %{y:.4f}<extra></extra>")
        lower = np.asarray(analysis.lower, float)
        fig.add_scatter(x=w, y=np.where(np.isfinite(lower), lower, None), mode="lines+markers", name="μ lower bound",
                        line=dict(color="#ff7f0e", dash="dash", width=1), marker=dict(size=4), connectgaps=False,
                        hovertemplate="ω %{x:.4g} rad/s<br>μ lower %{y:.4f}<extra></extra>")
    xs, ys = [], []
    left, right = lo_w / 2, hi_w * (1.02 if claims["controller"]["kind"] != "velocity" else 3)
    intervals = proved_intervals(claims)
    for a, b, beta in intervals:
        a, b = max(a, left), min(b, right)
        if b <= a:
            continue
        xs += [a, b, None]
        ys += [beta, beta, None]
    if xs:
        # markers at the ends: where one interval's scalings hand over to the next one's
        fig.add_scatter(x=xs, y=ys, mode="lines+markers", name=f"proved bound on each of its {len(intervals)} intervals",
                        line=dict(color="#2ca02c", width=3), marker=dict(size=5, symbol="line-ns-open"), opacity=0.7,
                        hovertemplate="ω %{x:.4g} rad/s<br>μ < %{y:.4f} proved<extra></extra>")
    fig.add_hline(y=1.0, line=dict(color="black", dash="dot", width=1), annotation_text="μ = 1")
    return fig


def _worst_table(a) -> str:
    from qcar.uncertainty.analysis import WORST_UNITS

    names = {"m_C": "chassis mass m_C", "c_C0": "strut stiffness c_C0", "d_C0": "strut damping d_C0",
             "d_add": "added strut damping (friction)", "delta_TP": "δ_TP (payload)", "delta_c": "δ_c",
             "delta_d": "δ_d", "delta_f": "δ_f (friction)"}
    rows = [[names.get(k, k), float(v), WORST_UNITS.get(k, "")] for k, v in a.worst.items()]
    scale = 1 / a.mu_upper_peak if a.mu_upper_peak > 0 and math.isfinite(a.mu_upper_peak) else math.nan
    where = ("outside the certified set: the uncertainty must grow by that factor before the loop can go unstable"
             if a.robustly_stable else "inside the certified set")
    return html.table(rows, header=["worst case", "value", "unit"],
                      caption=f"Worst case: the destabilising point at the margin (the uncertainty scaled by "
                              f"1/μ = {scale:.4g}), {where}")

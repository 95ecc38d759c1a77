"""A synthesised controller's section (``qcar synth --out``): the iterations, the weights it was
designed with, and its RS/RP μ on the sampled-data loop, all as its [provenance] records them."""
from __future__ import annotations

import math

import numpy as np

from qcar.io import html

from .figures import new_figure
from .section import ReportError, Section

__all__ = ["section", "weight_figure"]


def section(path) -> Section:
    import tomllib

    from qcar.io.infiles import CONTROLLER, read_text

    try:
        doc = tomllib.loads(read_text(path, CONTROLLER, option="", error=ReportError))
    except tomllib.TOMLDecodeError as exc:
        raise ReportError(f"{path}: not a controller file ({exc})") from None
    prov, ctrl = doc["provenance"], doc["controller"]
    rs, rp = _mu(prov.get("mu_rs_upper")), _mu(prov.get("mu_rp_upper"))
    ok = None if rs is None else rs < 1 and (rp is None or rp < 1)
    verdict = (f"sampled-data loop: RS μ {html.num(rs)} ({'<' if rs is not None and rs < 1 else '≥'} 1), RP μ "
               f"{html.num(rp)} ({'<' if rp is not None and rp < 1 else '≥'} 1)" if rs is not None
               else "no sampled-data check recorded")
    sec = Section("synthesis", str(path), f"Synthesis: {ctrl.get('description', path)}", verdict, ok)
    about = [("method", prov.get("method", "?") + (" (skew μ)" if prov.get("skew") else "")),
             ("payload", f"{prov['mass_range'][0]:g} – {prov['mass_range'][1]:g} kg" if "mass_range" in prov else "—"),
             ("design mass", html.num(prov.get("m_design"), unit="kg")),
             ("strut / input uncertainty", f"±{100 * prov.get('param_unc', math.nan):g} % / "
                                           f"{100 * prov.get('input_unc', math.nan):g} %"),
             ("LFR", prov.get("lfr", "—")),
             ("controller order", f"{prov.get('full_order', '?')} → {prov.get('order', '?')} "
                                  f"({prov.get('discretisation', '?')} at Ts = {ctrl.get('Ts', '?')} s, pre-warp "
                                  f"{html.num(prov.get('prewarp_rad_s'), unit='rad/s')})"),
             ("measurements", ", ".join(ctrl.get("inputs", []))),
             ("weights", f"{prov.get('weights_file', '—')} (sha256 {str(prov.get('weights_sha256', ''))[:16]}…)"),
             ("qcar", prov.get("qcar_version", "—"))]
    sec.add(html.fields(about, caption="Design"))
    sec.add(_mu_table(prov))
    gam, mus = prov.get("gamma") or [], prov.get("mu_iterations") or []
    if gam:
        sec.add(html.table([[k + 1, g, m] for k, (g, m) in enumerate(zip(gam, mus))],
                           header=["iteration", "γ (H∞ step)", "μ upper (synthesis structure)"], caption="Iterations"))
        fig = new_figure("Iterations", "iteration", "value", height=320)
        k = list(range(1, len(gam) + 1))
        fig.add_scatter(x=k, y=gam, mode="lines+markers", name="γ")
        fig.add_scatter(x=k, y=mus, mode="lines+markers", name="μ upper")
        fig.add_hline(y=1.0, line=dict(color="black", dash="dot", width=1))
        sec.add(fig)
    weights = _weights(path, sec)
    if weights is not None:
        sec.add(weight_figure(weights))
    return sec


def _mu(v):
    """A recorded μ (the file writes -1 for an infinite one)."""
    if v is None:
        return None
    return math.inf if v < 0 else float(v)


def _mu_table(prov: dict) -> str:
    rows = []
    for name, key in (("robust stability (RS)", "mu_rs"), ("robust performance (RP)", "mu_rp"),
                      ("skew μ of RP (δ_TP held)", "skew_mu_rp")):
        up, lo = _mu(prov.get(f"{key}_upper")), _mu(prov.get(f"{key}_lower"))
        if up is not None:
            rows.append([name, up, lo, "yes" if up < 1 else "no"])
    if not rows:
        return ""
    return html.table(rows, header=["sampled-data loop", "μ upper", "μ lower", "< 1"], caption="μ of the exported controller")


def _weights(path, sec: Section):
    """The weights the design recorded, when that file is at hand with the recorded digest."""
    from qcar.synthesis.design import load_design

    try:
        return load_design(path).weights
    except (OSError, ValueError) as exc:
        sec.note(f"weights not shown: {exc}")
        return None


def weight_figure(weights):
    """|W(jω)| of every weight (disturbances, noises, errors) over frequency [Hz]."""
    import control as ct

    f = np.geomspace(0.01, 500, 300)
    fig = new_figure("Weights |W(j2πf)|", "frequency f [Hz]", "|W|", logx=True)
    named = [("road velocity", weights.road), ("φ offset", weights.phi_offset)]
    named += [(f"noise {k}", w) for k, w in weights.noise.items()]
    named += [(f"error {k}", w) for k, w in weights.errors.items()]
    for name, w in named:
        mag = np.abs(np.atleast_1d(ct.frequency_response(w.tf(), 2 * np.pi * f).magnitude).ravel())
        fig.add_scatter(x=f, y=mag, mode="lines", name=name,
                        hovertemplate=f"{name}<br>f %{{x:.3g}} Hz<br>|W| %{{y:.4g}}<extra></extra>")
    fig.update_yaxes(type="log")
    return fig

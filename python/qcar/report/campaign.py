"""A campaign's section (its verdict against its certificate, the cases over the uncertain
parameters, the worst runs) and a stability map's section (``qcar campaign map``'s data)."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from qcar.io import html

from .figures import new_figure
from .section import ReportError, Section

__all__ = ["section", "map_section", "WORST_RUNS"]

WORST_RUNS = 10      # rows of each worst-runs table


def section(path, certificate=None, trust=()) -> Section:
    """The section of the results directory ``path`` (``certificate``: instead of the campaign's),
    its certificate verified with the public keys ``trust``."""
    from qcar.campaign import read_campaign, read_results
    from qcar.campaign.verdict import verdict

    try:
        meta = read_campaign(path)
        table = read_results(path)
    except (OSError, ValueError) as exc:
        raise ReportError(str(exc)) from None
    note = None
    try:
        v = verdict(table, meta, certificate, trust=trust)
    except (OSError, ValueError) as exc:     # the certificate named at run time is not readable here
        note = f"no verdict against the certificate: {exc}"
        bare = copy.deepcopy(meta)
        bare["campaign"]["certificate"] = ""
        v = verdict(table, bare)
    cols = {k: np.asarray(table[k].to_numpy(zero_copy_only=False)) for k in table.column_names}
    text, ok = _verdict_line(v)
    sec = Section("campaign", str(path), f"Campaign: {v['campaign']}", text, ok)
    if note:
        sec.note(note)
    sec.add(_counts(v))
    sec.add(case_map(cols, v))
    sec.add(*worst_runs(cols, v))
    return sec


def _verdict_line(v: dict) -> tuple[str, bool | None]:
    done = f"{v['cases']} of {v['expected_cases']} cases run, {v['stable']} stable"
    if "certificate" not in v:
        return f"{done}; no certificate to judge them against", None
    ins = v["inside"]
    ok = ins["stable"] == ins["cases"]
    return (f"{ins['stable']} of {ins['cases']} cases stable inside the certified set: "
            f"{'as certified' if ok else 'the certificate is contradicted'} ({done})"), ok


def _counts(v: dict) -> str:
    rows = [[c, r["cases"], r["stable"], r["max_abs_F_act"], r["rms_acc_max"]] for c, r in v["controllers"].items()]
    out = html.table(rows, header=["controller", "cases", "stable", "max |F_act| [N]", "max RMS z̈_C [m/s²]"],
                     caption=f"{v['samples']} samples of the uncertain model ({v['corners']} of them corners)")
    cert = v.get("certificate")
    if cert:
        out += html.fields([("certificate", cert["path"]), ("controller", cert["controller"]),
                            ("payload", f"{cert['mass_range'][0]:g} – {cert['mass_range'][1]:g} kg"),
                            ("strut uncertainty", f"±{100 * cert['param_unc']:g} %"),
                            ("μ upper peak", html.num(cert["mu_upper_peak"])),
                            ("inside / outside the set", f"{v['inside']['stable']}/{v['inside']['cases']} stable, "
                                                          f"{v['outside']['stable']}/{v['outside']['cases']} stable")],
                           caption="Against the certificate")
    return out


def case_map(cols: dict, v: dict):
    """The cases over payload and strut stiffness, stable and unstable apart, one colour per
    controller (hover: the case, its road, verdict and peak force)."""
    fig = new_figure("Cases over the uncertain parameters (× unstable)", "chassis mass m_C [kg]",
                     "strut stiffness c_C0 / c̄ − 1 [%]", height=420)
    dev = 100 * (cols["c_C0"] / cols["c_bar"] - 1)
    for c in v["controllers"]:
        for stable in (True, False):
            sel = (cols["controller"] == c) & (cols["stable"].astype(bool) == stable)
            if not sel.any():
                continue
            text = [f"case {i}: {r}, {vd}, max |F_act| {f:.0f} N, d_C0 {d:.0f} N s/m" for i, r, vd, f, d in
                    zip(cols["case_id"][sel], cols["road"][sel], cols["verdict"][sel], cols["max_abs_F_act"][sel],
                        cols["d_C0"][sel])]
            fig.add_scatter(x=cols["m_C"][sel], y=dev[sel], mode="markers", name=f"{c}: {'stable' if stable else 'unstable'}",
                            marker=dict(symbol="circle" if stable else "x", size=8 if stable else 11),
                            text=text, hovertemplate="%{text}<br>m_C %{x:.2f} kg, c_C0 %{y:+.1f} %<extra></extra>")
    cert = v.get("certificate")
    if cert:
        lo, hi = cert["mass_range"]
        eta = 100 * cert["param_unc"]
        fig.add_shape(type="rect", x0=lo, x1=hi, y0=-eta, y1=eta, line=dict(color="#2ca02c", dash="dash"),
                      fillcolor="rgba(44,160,44,0.06)")
        fig.add_annotation(x=hi, y=eta, text="certified set", showarrow=False, xanchor="right", yanchor="bottom")
    return fig


def worst_runs(cols: dict, v: dict) -> list[str]:
    """The unstable cases inside the certified set (all), then the runs with the largest peak
    force and the largest RMS acceleration."""
    from qcar.plant.simulation import run_verdict

    out = []
    bad = v.get("unstable_inside") or []
    if bad:
        rows = [[r["case_id"], r["controller"], r["m_C"], r["c_C0"], r["d_C0"], r["road"], run_verdict(r)]
                for r in bad]
        out.append(html.table(rows, header=["case", "controller", "m_C [kg]", "c_C0 [N/m]", "d_C0 [N s/m]", "road",
                                            "verdict"], caption="UNSTABLE inside the certified set"))
    head = ["case", "controller", "m_C [kg]", "c_C0 [N/m]", "d_C0 [N s/m]", "road", "max |F_act| [N]",
            "RMS z̈_C [m/s²]", "verdict"]
    for key, what in (("max_abs_F_act", "largest peak force"), ("rms_acc", "largest RMS chassis acceleration")):
        order = np.argsort(-cols[key], kind="stable")[:WORST_RUNS]
        rows = [[int(cols["case_id"][i]), str(cols["controller"][i]), float(cols["m_C"][i]), float(cols["c_C0"][i]),
                 float(cols["d_C0"][i]), str(cols["road"][i]), float(cols["max_abs_F_act"][i]), float(cols["rms_acc"][i]),
                 run_verdict({k: _plain(cols[k][i]) for k in _VERDICT_KEYS if k in cols})] for i in order]
        out.append(html.table(rows, header=head, caption=f"Worst runs: {what}"))
    return out


_VERDICT_KEYS = ("verdict", "ended", "reason", "decay_rate", "cycle_amplitude", "cycle_force", "cycle_frequency")


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def map_section(path) -> Section:
    """The section of a stability map's JSON (``qcar campaign map``)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        nl, mu = data["nonlinear"], data["mu"]
        masses = [float(r["m_C"]) for r in nl]
        stable = [float(r["R_stable"]) for r in nl]
        unstable = [None if r["R_unstable"] is None else float(r["R_unstable"]) for r in nl]
        ranges = [([float(m) for m in r["m_range"]], float(r["R_stable"])) for r in mu]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ReportError(f"{path}: not a stability map qcar campaign map wrote ({type(exc).__name__}: {exc})") from None
    weakest = max(stable) if stable else None
    text = (f"nonlinear rig stable down to R = {weakest:g} N s/m at every mass tested" if weakest is not None
            else "no nonlinear limit computed")
    sec = Section("stability map", str(path), f"Stability map: {data.get('road', '')}", text, None)
    fig = new_figure("Stability map: the most negative stable gain R over the payload", "chassis mass m_C [kg]",
                     "velocity feedback gain R [N s/m]")
    fig.add_scatter(x=masses, y=stable, mode="lines+markers", name="nonlinear rig: most negative stable R",
                    hovertemplate="m_C %{x:g} kg<br>stable at R = %{y:.0f} N s/m<extra></extra>")
    fig.add_scatter(x=masses, y=[u if u is not None else s for u, s in zip(unstable, stable)], mode="lines",
                    name="first unstable R found", fill="tonexty", line=dict(dash="dot"),
                    hovertemplate="m_C %{x:g} kg<br>unstable at R = %{y:.0f} N s/m<extra></extra>")
    for i, ((lo, hi), R) in enumerate(ranges):
        fig.add_scatter(x=[lo, hi], y=[R, R], mode="lines", line=dict(color="#d62728", width=4),
                        name="μ: robustly stable R on the sub-range", showlegend=i == 0, legendgroup="mu",
                        hovertemplate=f"{lo:g}–{hi:g} kg: robustly stable at R = {R:.0f} N s/m<extra></extra>")
    sec.add(fig)
    rows = [[m, s, "—" if u is None else u] for m, s, u in zip(masses, stable, unstable)]
    sec.add(html.table(rows, header=["m_C [kg]", "most negative stable R [N s/m]", "first unstable R [N s/m]"]))
    return sec

"""Figures and text reports (matplotlib, no screen needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _save(fig, path, option: str = "--plot") -> None:
    """Writes the figure atomically (no half-written PNG on error; the directory must exist)."""
    from qcar.outfiles import atomic_path

    try:
        with atomic_path(path, option) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)


def plot_passive_vs_active(passive, active, path, title="", signal="z_C") -> None:
    """Paper Fig. 8 style: chassis displacement z_C(t) (deviation from the trim), passive vs active."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for res, label, style in ((passive, "passive", "-"), (active, f"active ({active.controller})", "-")):
        ax.plot(res.t, 1e3 * (res[signal] - res[signal][0]), style, lw=1.0, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{signal} - {signal}(0) [mm]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    if title:
        ax.set_title(title)
    _save(fig, path)


def metrics_table(rows: list[dict]) -> str:
    """Rows of {case, rms_acc, rms_z_C, rms_travel, rms_tyre, max_abs_F_act} as an aligned text table.
    z_C is the chassis displacement from its trim (what the paper's Fig. 8 shows)."""
    head = (f"{'case':<34} {'RMS z_C_ddot':>13} {'RMS z_C':>8} {'RMS travel':>11} {'RMS dyn. tyre':>14} "
            f"{'max |F_act|':>12}")
    unit = f"{'':<34} {'[m/s^2]':>13} {'[mm]':>8} {'[mm]':>11} {'load [N]':>14} {'[N]':>12}"
    lines = [head, unit]
    for r in rows:
        lines.append(f"{r['case']:<34} {r['rms_acc']:>13.3f} {1e3 * r['rms_z_C']:>8.2f} {1e3 * r['rms_travel']:>11.2f} "
                     f"{r['rms_tyre']:>14.1f} {r['max_abs_F_act']:>12.0f}")
    return "\n".join(lines)


def plot_mu_bounds(curves, path, title="") -> None:
    """Paper Fig. 9 style: mu upper and lower bounds over frequency [rad/s, as the command prints],
    one colour per analysis, the robust-stability limit mu = 1 dashed.  ``curves``: a list of
    (label, omega [rad/s], upper, lower); a lower bound computed only near the peaks (NaN
    elsewhere) is drawn as dashed pieces through its points, broken where it was not computed."""
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for label, omega, upper, lower in curves:
        w = np.asarray(omega, float)
        up, lo = np.asarray(upper, float), np.asarray(lower, float)
        ok = w > 0
        (line,) = ax.semilogx(w[ok], up[ok], "-", lw=1.4, label=f"{label}: upper bound")
        # NaN where the lower bound was not computed: the line breaks there instead of bridging
        ax.semilogx(w[ok], lo[ok], "--", marker=".", ms=5, color=line.get_color(), lw=1.0,
                    label=f"{label}: lower bound")
    ax.axhline(1.0, color="k", ls=":", lw=0.9)
    ax.set_xlabel("frequency omega [rad/s]")
    ax.set_ylabel("mu")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    _save(fig, path)


def plot_trim_fit(delta_pts, y_pts, delta_dense, y_dense, y_fit, path, title="", ylabel="", mass_axis=None) -> None:
    """Paper Fig. 5 style: one system-matrix entry over delta_TP: the trim points (x), the
    rational fit (solid) and the exact linearisation on a dense grid (dotted).  ``mass_axis``:
    (delta -> kg, kg -> delta) for a top axis in chassis mass."""
    fig, ax = plt.subplots(figsize=(6.5, 3.9))
    ax.plot(delta_dense, y_fit, "-", label="rational fit")
    ax.plot(delta_dense, y_dense, ":", label="direct linearisation")
    ax.plot(delta_pts, y_pts, "x", ms=8, mew=2, label="trim points (fitted)")
    ax.set_xlabel("delta_TP (trim-point variable, eq. 18) [-]")
    ax.set_ylabel(ylabel)
    if mass_axis is not None:
        top = ax.secondary_xaxis("top", functions=mass_axis)
        top.set_xlabel("chassis mass m_C [kg]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    _save(fig, path)

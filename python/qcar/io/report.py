"""Figures and text reports (matplotlib, no screen needed).

``pyplot()`` and ``save_figure()`` serve every figure of the package (atomic PNG writes)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["pyplot", "check_figure", "save_figure", "plot_passive_vs_active", "metrics_table", "plot_mu_bounds", "plot_trim_fit",
           "plot_compare_time", "plot_rms_vs_mass", "compare_table"]


def pyplot():
    """matplotlib.pyplot on the Agg backend (no screen), imported on first use: the text reports
    (metrics_table, compare_table) that qcar simulate and compare print do not need its ~0.5 s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def check_figure(path, option: str = "--plot") -> Path:
    """``path`` if it is a writable output (qcar.io.outfiles.check_output) in a format matplotlib
    writes (its suffix; none is PNG): refused before the work, not when the figure is saved."""
    from matplotlib.backend_bases import FigureCanvasBase

    from qcar.io.outfiles import OutputError, check_output

    path = check_output(path, option)
    kind = path.suffix.lstrip(".").lower() or "png"
    formats = FigureCanvasBase.get_supported_filetypes()
    if kind not in formats:
        raise OutputError(f"{option} {path}: matplotlib cannot write .{kind} figures; use one of "
                          f"{', '.join(sorted(formats))}")
    return path


def save_figure(fig, path, option: str = "--plot", dpi: int = 130) -> None:
    """Writes the figure atomically (no half-written PNG on error; the directory must exist)."""
    from qcar.io.outfiles import atomic_path

    try:
        with atomic_path(path, option) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    finally:
        pyplot().close(fig)


def plot_passive_vs_active(passive, active, path, title="", signal="z_C") -> None:
    """Paper Fig. 8 style: chassis displacement z_C(t) (deviation from the trim), passive vs active."""
    fig, ax = pyplot().subplots(figsize=(8, 3.6))
    for res, label, style in ((passive, "passive", "-"), (active, f"active ({active.controller})", "-")):
        ax.plot(res.t, 1e3 * (res[signal] - res[signal][0]), style, lw=1.0, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{signal} - {signal}(0) [mm]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    if title:
        ax.set_title(title)
    save_figure(fig, path)


def metrics_table(rows: list[dict]) -> str:
    """Rows of {case, rms_acc, rms_z_C, rms_travel, rms_tyre, max_abs_F_act, verdict} as an aligned
    text table. z_C is the chassis displacement from its trim (what the paper's Fig. 8 shows)."""
    head = (f"{'case':<34} {'RMS z_C_ddot':>13} {'RMS z_C':>8} {'RMS travel':>11} {'RMS dyn. tyre':>14} "
            f"{'max |F_act|':>12}  verdict")
    unit = f"{'':<34} {'[m/s^2]':>13} {'[mm]':>8} {'[mm]':>11} {'load [N]':>14} {'[N]':>12}"
    lines = [head, unit]
    for r in rows:
        lines.append(f"{r['case']:<34} {r['rms_acc']:>13.3f} {1e3 * r['rms_z_C']:>8.2f} {1e3 * r['rms_travel']:>11.2f} "
                     f"{r['rms_tyre']:>14.1f} {r['max_abs_F_act']:>12.0f}  {r['verdict']}")
    return "\n".join(lines)


def plot_mu_bounds(curves, path, title="", nyquist=None) -> None:
    """Paper Fig. 9 style: mu upper and lower bounds over frequency [rad/s, as the command prints],
    one colour per analysis, the robust-stability limit mu = 1 dashed.  ``curves``: a list of
    (label, omega [rad/s], upper, lower); a lower bound computed only near the peaks (NaN
    elsewhere) is drawn as dashed pieces through its points, broken where it was not computed.
    ``nyquist`` [rad/s]: a sampled-data loop's pi/Ts, marked by a vertical line (there the loop's
    matrix is real and the bounds may part; docs/sampled-data.md)."""
    import numpy as np

    fig, ax = pyplot().subplots(figsize=(7, 3.8))
    for label, omega, upper, lower in curves:
        w = np.asarray(omega, float)
        up, lo = np.asarray(upper, float), np.asarray(lower, float)
        ok = w > 0
        (line,) = ax.semilogx(w[ok], up[ok], "-", lw=1.4, label=f"{label}: upper bound")
        # NaN where the lower bound was not computed: the line breaks there instead of bridging
        ax.semilogx(w[ok], lo[ok], "--", marker=".", ms=5, color=line.get_color(), lw=1.0,
                    label=f"{label}: lower bound")
    ax.axhline(1.0, color="k", ls=":", lw=0.9)
    if nyquist:
        ax.axvline(nyquist, color="0.4", ls="-.", lw=0.9, label=f"Nyquist pi/Ts = {nyquist:.0f} rad/s")
    ax.set_xlabel("frequency omega [rad/s]")
    ax.set_ylabel("mu")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    save_figure(fig, path)


def plot_trim_fit(delta_pts, y_pts, delta_dense, y_dense, y_fit, path, title="", ylabel="", mass_axis=None) -> None:
    """Paper Fig. 5 style: one system-matrix entry over delta_TP: the trim points (x), the
    rational fit (solid) and the exact linearisation on a dense grid (dotted).  ``mass_axis``:
    (delta -> kg, kg -> delta) for a top axis in chassis mass."""
    fig, ax = pyplot().subplots(figsize=(6.5, 3.9))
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
    save_figure(fig, path)


def plot_compare_time(comparison, road: str, path, signal: str = "z_C", title: str = "") -> None:
    """Paper Fig. 8 style, overlaid: signal(t) - signal(0) of every controller, one panel per mass
    (the first seed of a random road)."""
    masses = comparison.masses
    fig, axes = pyplot().subplots(len(masses), 1, figsize=(8, 2.4 * len(masses)), sharex=True, squeeze=False)
    scale, unit = (1e3, "mm") if signal in ("z_C", "travel", "z_R", "z_W") else (1.0, "")
    for ax, m in zip(axes[:, 0], masses):
        for c in comparison.controllers:
            res = comparison.signals[(c, m, road)]
            ax.plot(res.t, scale * (res[signal] - res[signal][0]), lw=0.9, label=c)
        ax.set_ylabel(f"{m:g} kg: {signal} [{unit}]" if unit else f"{m:g} kg: {signal}")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(title or f"{road}: {signal} - {signal}(0)")
    save_figure(fig, path)


def plot_rms_vs_mass(comparison, path, metric: str = "rms_acc", label: str = "RMS chassis acceleration [m/s^2]") -> None:
    """``metric`` (seed mean, with the seeds' min-max as error bars) against the payload, one line
    per controller, one panel per road."""
    import numpy as np

    roads = comparison.roads
    fig, axes = pyplot().subplots(1, len(roads), figsize=(5 * len(roads), 3.6), squeeze=False)
    for ax, road in zip(axes[0], roads):
        for c in comparison.controllers:
            mean, lo, hi = [], [], []
            for m in comparison.masses:
                vals = [r[metric] for r in comparison.runs if r["controller"] == c and r["m_C"] == m and r["road"] == road]
                mean.append(np.mean(vals))
                lo.append(mean[-1] - min(vals))
                hi.append(max(vals) - mean[-1])
            ax.errorbar(comparison.masses, mean, yerr=[lo, hi], marker="o", capsize=3, label=c)
        ax.set_xlabel("chassis mass m_C [kg]")
        ax.set_ylabel(label)
        ax.set_title(road)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path)


def compare_table(table: list[dict]) -> str:
    """qcar compare's rows (controller, m_C, road, seed means) as an aligned text table, with the
    ratio to the passive rig where it ran."""
    head = (f"{'controller':<34} {'m_C':>5} {'road':<16} {'RMS z_C_ddot':>12} {'vs pass.':>8} {'RMS travel':>10} "
            f"{'RMS dyn.tyre':>12} {'max|F_act|':>10}  worst verdict")
    unit = f"{'':<34} {'[kg]':>5} {'':<16} {'[m/s^2]':>12} {'':>8} {'[mm]':>10} {'load [N]':>12} {'[N]':>10}"
    lines = [head, unit]
    for r in table:
        ratio = r.get("rms_acc_vs_passive")
        lines.append(f"{r['controller'][-34:]:<34} {r['m_C']:>5g} {r['road'][:16]:<16} {r['rms_acc']:>12.3f} "
                     f"{'' if ratio is None else f'{100 * (ratio - 1):+.1f} %':>8} {1e3 * r['rms_travel']:>10.2f} "
                     f"{r['rms_tyre']:>12.1f} {r['max_abs_F_act']:>10.0f}  {r['verdict']}")
    return "\n".join(lines)

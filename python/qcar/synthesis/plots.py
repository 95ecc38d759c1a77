"""Figures of a synthesis: RS and RP mu of the sampled-data loop over frequency."""
from __future__ import annotations

import numpy as np


def plot_check(check, path, title: str = "", option: str = "--plot", nyquist: float | None = None) -> None:
    """Upper and lower mu bounds (RS and RP) of a DiscreteMu over frequency [rad/s, the unit of
    qcar mu's plot and of both commands' JSON], written atomically; ``nyquist``: pi/Ts [rad/s],
    marked (the check's grid ends just below it, docs/sampled-data.md)."""
    from qcar.io.report import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for (w, up, lo), name, col in ((check.rs_curve, "RS", "C0"), (check.rp_curve, "RP", "C3")):
        f = np.asarray(w, float)
        ax.semilogx(f, up, color=col, label=f"{name} upper (peak {np.nanmax(up):.3f})")
        ok = np.isfinite(lo)
        ax.semilogx(f[ok], np.asarray(lo)[ok], "o", ms=3, color=col, label=f"{name} lower")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    if nyquist:
        ax.axvline(nyquist, color="0.4", ls="-.", lw=0.9, label=f"Nyquist pi/Ts = {nyquist:.0f} rad/s")
    ax.set_xlabel("frequency omega [rad/s]")
    ax.set_ylabel("mu")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, option, dpi=120)

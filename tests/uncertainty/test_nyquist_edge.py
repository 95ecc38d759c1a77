"""The rise of the sampled-data loop's mu upper bound in the last 0.2 % below Nyquist (qcar mu
--controller velocity:-3000 --mass 60:125 --param-unc 0.3 --input-unc 0.1: 0.148 -> 0.329 above
3136 rad/s, pi/Ts = 3141.6 rad/s) is the bound, not the loop's mu there: at z = -1 the loop's matrix
is real and a real perturbation (a real closed-loop pole leaving through z = -1) of radius 3.04 makes
I - M Delta singular, so mu(pi/Ts) >= 0.32; a few rad/s below, the same real perturbation needs a
Delta_act of size > 100, and a search exact in delta_d and Delta_act finds no singular perturbation
within radius 3.1, while the D-G upper bound already sits at the Nyquist value."""
import math

import numpy as np
import pytest

import qcar
from qcar import uncertainty as U
from qcar.robust import mussv
from qcar.robust.frequency import freq_resp, lft_matrices
from qcar.uncertainty.loops import controller_plant, discrete_closed_loop

TS = 1e-3
RADIUS = 3.1          # 1 / 0.3226: below the upper bound's 0.329, above the lower bound's 0.146


@pytest.fixture(scope="module")
def loop():
    p = qcar.Params.testrig()
    spec = U.UncertaintySpec(m_range=(60.0, 125.0), eta_c=0.3, eta_d=0.3, input_unc=0.1).check(p)
    ctrl = qcar.controllers.parse_controller_spec("velocity:-3000")
    cl = discrete_closed_loop(p, controller_plant(p, spec, ctrl, Ts=TS), spec, ctrl, TS, 1)
    A, B, C, D, blk, names, nw, nz, dt, _ = lft_matrices(cl)
    assert names == ["delta_c", "delta_d", "delta_TP", "Delta_act"] and [list(b) for b in blk] == \
        [[-1, 0], [-1, 0], [-5, 0], [1, 1]]
    return lambda w: freq_resp(A, B[:, :nw], C[:nz], D[:nz, :nw], [w], dt)[0], blk


def _smallest_act(M, r, tps, cs):
    """Over the grid of (delta_TP, delta_c) and every real |delta_d| <= r: the smallest |Delta_act|
    with det(I - M Delta) = 0 (bi-affine in delta_d and Delta_act: Delta_act(d) = (1 - d q11) /
    (q22 - d det Q), Q the (delta_d, Delta_act) part of (I - M D_rest)^-1 M; the minimum over d
    is at an end of [-r, r] or a stationary point of |Delta_act(d)|^2, a ratio of quadratics)."""
    n = M.shape[0]
    TP, Cc = (a.ravel() for a in np.meshgrid(tps, cs, indexing="ij"))
    dv = np.zeros((len(TP), n))
    dv[:, 0], dv[:, 2:7] = Cc, TP[:, None]
    X = np.eye(n)[None] - M[None] * dv[:, None, :]
    Q = np.linalg.solve(X, np.broadcast_to(M[:, [1, 7]], (len(TP), n, 2)))[:, [1, 7], :]
    q11, q22 = Q[:, 0, 0], Q[:, 1, 1]
    e = q11 * q22 - Q[:, 0, 1] * Q[:, 1, 0]
    a0, a1, a2 = 1.0, -2 * q11.real, np.abs(q11) ** 2
    b0, b1, b2 = np.abs(q22) ** 2, -2 * (q22 * np.conj(e)).real, np.abs(e) ** 2
    c2, c1, c0 = a2 * b1 - a1 * b2, 2 * (a2 * b0 - a0 * b2), a1 * b0 - a0 * b1
    disc = np.sqrt((c1 ** 2 - 4 * c2 * c0).astype(complex))
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = [(-c1 + disc) / (2 * c2), (-c1 - disc) / (2 * c2), -c0 / c1 + 0j]
        cands = [np.full(len(TP), -r), np.full(len(TP), r)] + \
            [np.where((np.abs(z.imag) < 1e-9 * np.maximum(1, np.abs(z))) & (np.abs(z.real) <= r), z.real, r)
             for z in roots]
        need = np.min([np.abs((1 - d * q11) / (q22 - d * e)) for d in cands], axis=0)
    need = np.where(np.isfinite(need), need, np.inf)
    i = int(np.argmin(need))
    return need[i], TP[i]


def _search(M, r):
    """The smallest Delta_act found within radius r: a grid over delta_TP (the repeated real atom,
    where the singular set is thin) refined around its best point, delta_c on a grid."""
    lo, hi, best = -r, r, math.inf
    cs = np.linspace(-r, r, 61)
    for _ in range(8):
        tps = np.linspace(lo, hi, 1001)
        need, tp = _smallest_act(M, r, tps, cs)
        best = min(best, need)
        h = 3 * (hi - lo) / 1000
        lo, hi = max(-r, tp - h), min(r, tp + h)
    return best


def test_at_nyquist_a_real_perturbation_makes_the_loop_singular(loop):
    resp, blk = loop
    M = resp(math.pi / TS)
    assert np.max(np.abs(M.imag)) < 1e-9 * np.max(np.abs(M))    # z = -1: the loop's matrix is real
    assert _search(M, RADIUS) < 1e-3 * RADIUS                    # Delta_act ~ 0: a real singularity
    r = mussv(M[None], blk)
    assert float(r.upper[0]) >= 1 / RADIUS                       # the bound is right there


def test_just_below_nyquist_the_upper_bound_is_not_attained(loop):
    resp, blk = loop
    for w in (3137.4, 3138.4):      # the grid's last points (0.999 pi/Ts = 3138.4 rad/s)
        M = resp(w)
        r = mussv(M[None], blk)
        upper, lower = float(r.upper[0]), float(r.lower[0])
        assert upper > 1 / RADIUS and lower < 0.16          # the bounds part here
        # no perturbation within radius 3.1 is singular: mu < 1 / 3.1 < the upper bound
        assert _search(M, RADIUS) > 10 * RADIUS
    # a little further down the bounds meet again
    r = mussv(resp(3130.0)[None], blk)
    assert float(r.upper[0]) <= 1.02 * float(r.lower[0])


def test_the_mu_plot_marks_the_nyquist_frequency(tmp_path, monkeypatch):
    from qcar.io import report

    figs = []
    monkeypatch.setattr(report, "save_figure", lambda fig, path: figs.append(fig))
    w = np.geomspace(1, 0.999 * math.pi / TS, 50)
    report.plot_mu_bounds([("K", w, 0.2 + 0 * w, 0.2 + 0 * w)], tmp_path / "mu.png", nyquist=math.pi / TS)
    report.plot_mu_bounds([("K", w, 0.2 + 0 * w, 0.2 + 0 * w)], tmp_path / "mu.png")
    marked = [[ln for ln in f.axes[0].get_lines() if "Nyquist" in ln.get_label()] for f in figs]
    assert [len(m) for m in marked] == [1, 0]
    assert np.allclose(marked[0][0].get_xdata(), math.pi / TS)

"""The speed work on the whole-axis proof and the sweep (issue 11, item 5), checked against
independent truth: the worst-case gain of two second-order sections in closed form, |M| of a
complex scalar, the defining property of an interval's radius, and the D-G certificate of
every warm-started frame on M itself."""
import control as ct
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from qcar.robust import check_certificate, feedback, mussv, ureal, wcgain
from qcar.robust.analysis import skew_mussv
from qcar.robust.frequency import freq_resp, lft_matrices
from qcar.robust.mu import mu_sweep
from qcar.robust.mu import upper as upper_mod
from qcar.robust.mu.intervals import LFTData, _Expansion, proves, radii, radius
from qcar.robust.mu.structure import BlockStructure, MuInputError
from qcar.robust.mu.upper import check_upper_bound


def two_sections():
    """G = 1 / ((s^2 + c1 s + k1)(s^2 + 0.3 s + k2)) and its exact worst-case gain at w: c1 at
    its minimum and k1, k2 as close to w^2 as their ranges allow."""
    integ = ct.tf(1, [1, 0])
    c1, k1, k2 = ureal("c1", 0.4, percent=30), ureal("k1", 1.0, percent=20), ureal("k2", 4.0, percent=20)
    G = feedback(integ * feedback(integ, c1), k1) * feedback(integ * feedback(integ, 0.3), k2)

    def gain(w):
        a, b = np.clip(w * w, 0.8, 1.2), np.clip(w * w, 3.2, 4.8)
        return 1 / (abs(a - w * w + 0.28j * w) * abs(b - w * w + 0.3j * w))
    return G, gain


def test_wcgain_proof_is_tight_on_three_real_parameters():
    # the exact worst-case gain is a one-dimensional maximisation.  The proof used to climb ~6
    # levels of g and end 3 % above it (a level that rose with every point certified just at
    # its target)
    G, gain = two_sections()
    ws = np.linspace(0.01, 5, 50001)
    k = int(np.argmax(gain(ws)))
    exact = -minimize_scalar(lambda w: -gain(w), bracket=(ws[k - 1], ws[k], ws[k + 1]), tol=1e-12).fun
    res = wcgain(G)
    assert res.guarantee == "whole frequency axis"
    assert res.lower <= exact <= res.upper
    assert res.upper <= exact * 1.01 and res.lower >= exact * (1 - 1e-3)
    chk = check_certificate(res, G)
    assert chk and chk.upper == pytest.approx(res.upper, rel=1e-12)


def test_batched_radii_have_the_defining_property():
    # radius r: the scalings prove the level on |w' - w| <= r and (bisection to 2 %) not on 1.021 r
    sys = ct.ss(ct.tf([1, 0.5, 4], [1, 0.2, 1]) * ct.tf([2], [1, 0.05, 9]))
    data = LFTData(sys.A, sys.B, sys.C, sys.D)
    blk = [[1, 0]]
    ws = np.array([0.0, 0.3, 0.99, 1.0, 2.0, 2.9, 3.0, 3.1, 10.0])
    res = mussv(data.responses(ws), blk, lower=False)
    items = [(w, u * (1 + f), res.scalings.D_l[i], res.scalings.D_r[i], res.scalings.G[i])
             for i, (w, u) in enumerate(zip(ws, res.upper)) for f in (1e-3, 0.1)]
    r = radii(data, items)
    assert np.all(r > 0)
    for it, ri in zip(items, r):
        assert proves(data, *it, ri)
        assert not proves(data, *it, 1.021 * ri)
        assert radius(data, *it) == ri  # one at a time: the same bisection
    below = (ws[4], 0.5 * res.upper[4], res.scalings.D_l[4], res.scalings.D_r[4], res.scalings.G[4])
    assert radii(data, [below])[0] == 0.0 and not _Expansion(data, *below).bound(0.0) <= 1


def test_sweep_skips_lower_bounds_that_cannot_raise_the_peak():
    # complex scalar: mu = |M|.  The second resonance (peak 3) lies below the first one's
    # verified lower bound (10), so none of its band needs a lower bound
    G = ct.tf([0.2], [1, 0.02, 1]) + ct.tf([6.0], [1, 0.2, 100])  # peaks 10 at 1 rad/s, 3 at 10 rad/s
    resp = lambda w: np.asarray(G(1j * np.asarray(w)), complex).reshape(-1, 1, 1)
    grid = np.geomspace(0.1, 100, 80)
    calls = []

    def counting(Ms, blk, lower=True, **kw):
        if lower:
            calls.append(len(Ms))
        return mussv(Ms, blk, lower=lower, **kw)

    sw = mu_sweep(resp, [[1, 0]], grid, solver=counting)
    exact = -minimize_scalar(lambda w: -abs(resp([w])[0, 0, 0]), bounds=(0.9, 1.1), method="bounded",
                             options={"xatol": 1e-12}).fun
    # What the sweep guarantees: the peak's grid neighbours lie within freq_rtol (1e-4, relative)
    # of each other, so the true maximum is at most half that span from a grid point; near a
    # resonance of damping zeta, |M| falls by 1/sqrt(1 + (dw / (zeta w0))^2) ~ 1 - (dw/(zeta w0))^2 / 2
    # there, i.e. by at most (0.5e-4 / 0.01)^2 / 2 = 1.25e-5 of the peak (zeta = 0.01 at w0 = 1).
    # (The peak is at sqrt(1 - 2 zeta^2) ~ 0.9999 rad/s, not at the grid point 1.0.)
    ws = np.sort(sw.omega)
    k = int(np.searchsorted(ws, sw.peak_frequency))
    assert ws[k] == sw.peak_frequency and ws[k + 1] - ws[k - 1] <= 1e-4 * ws[k]
    zeta, half_span = 0.01, 0.5e-4
    assert sw.peak_lower <= exact <= sw.peak_upper * (1 + 0.5 * (half_span / zeta) ** 2)
    assert sw.peak_lower == pytest.approx(sw.peak_upper, rel=1e-9)
    assert sum(calls) == 1  # the peak itself; its band and the second peak are all below it
    second = (sw.omega > 8) & (sw.omega < 12)
    assert second.any() and np.all(np.isnan(sw.lower[second])) and np.all(sw.upper[second] < sw.peak_lower)


def test_warm_started_frames_are_certified_and_a_useless_start_is_ignored():
    blk = [[-4, 0], [2, 2], [1, 0]]  # a repeated real block: the frame rotates it
    st = BlockStructure(blk)
    rng = np.random.default_rng(3)
    n = (st.rows, st.cols)
    M0, M1 = (rng.standard_normal(n) + 1j * rng.standard_normal(n) for _ in range(2))
    scale = np.exp(2 * rng.standard_normal(st.cols))
    stack = np.array([(M0 + t * M1) * scale[None, :] / scale[:, None] for t in np.linspace(0, 1, 12)])
    used = []
    warm = upper_mod._warm_start

    def spy(Mo, rep, e, start):
        out = warm(Mo, rep, e, start)
        used.append(out[0] is not None)
        return out

    upper_mod._warm_start = spy
    try:
        res = mussv(stack, blk, engine="cpp")
    finally:
        upper_mod._warm_start = warm
    assert any(used)  # the neighbours' frames were used
    for k, M in enumerate(stack):
        sc = type(res.scalings)(res.scalings.D_l[k], res.scalings.D_r[k], res.scalings.G[k])
        assert check_upper_bound(M, blk, res.upper[k] * (1 + 1e-9), sc)[0]
        assert res.lower[k] <= res.upper[k]
    # a start that balances worse than Osborne's frame is ignored: the cold frame exactly
    Mp = st.pad(stack[:1])
    x = upper_mod.osborne(Mp, st, engine="cpp")[0]
    cold = upper_mod.block_frame(Mp[0], st, x, engine="cpp")
    bad = np.diag(np.exp(8 * rng.standard_normal(st.size))).astype(complex)
    for start in (bad, np.eye(st.size + 1)):
        again = upper_mod.block_frame(Mp[0], st, x, engine="cpp", start=start)
        for a, b in zip(cold, again):
            np.testing.assert_array_equal(a, b)


def test_skew_mussv_bracket_keeps_the_bounds_and_drops_points_below_the_floor():
    G, gain = two_sections()
    A, B, C, D, blk, names, nw, nz, dt, atoms = lft_matrices(G)
    blk = np.vstack([blk, [[D.shape[1] - nw, D.shape[0] - nz]]])
    fixed = [True] * (len(blk) - 1) + [False]
    for w in (0.5, 0.8863, 1.3):
        M = freq_resp(A, B, C, D, [w], 0)[0]
        exact = gain(w)  # skew mu of the whole LFT at w: the worst-case gain there
        plain = skew_mussv(M, blk, fixed)
        hinted = skew_mussv(M, blk, fixed, bracket=(0.9 * exact, 1.01 * exact))
        for r in (plain, hinted):
            assert r.lower <= exact <= r.upper <= exact * (1 + 5e-3)
        below = skew_mussv(M, blk, fixed, bracket=(1.05 * exact, 2 * exact))
        assert below.lower == 0 and below.upper == 1.05 * exact
    with pytest.raises(MuInputError):
        skew_mussv(M, blk, fixed, bracket=(0.0, 1.0))

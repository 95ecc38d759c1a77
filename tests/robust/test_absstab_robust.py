"""The Zames-Falb frequency condition of a fixed multiplier proved over an uncertain system
(qcar.robust.absstab_robust) against closed forms: the circle criterion on b/(z - a) with an
uncertain gain (its robust limit is the interval's upper end's), a multiplier with causal and
anticausal taps against its own frequency response, and a dense evaluation over frequency and
the parameter (the condition is affine in the gain, so its worst case is at an end)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from qcar.robust import tf, ureal
from qcar.robust.absstab import Multiplier
from qcar.robust.absstab_robust import check_fdi, fdi_system, multiplier_system, robust_fdi


def _loop(a, b, lo, hi):
    """g b / (z - a), g uncertain in [lo, hi] (dt = 1)."""
    return ureal("g", 0.5 * (lo + hi), range=(lo, hi)) * tf([b], [1.0, -a], 1)


def _nu(w):
    return np.tan(np.asarray(w) / 2)


def test_multiplier_system_is_the_multiplier_on_the_circle():
    M = Multiplier(1.0, np.array([0.3, -0.1, 0.05]), np.array([0.2, 0.0, -0.15]))
    S = multiplier_system(M)
    w = np.array([0.0, 0.01, 0.7, 2.0, 3.1])
    got = [complex((S.C @ np.linalg.solve(1j * v * np.eye(S.nstates) - S.A, S.B) + S.D)[0, 0]) for v in _nu(w)]
    assert np.allclose(got, M.response(w), rtol=1e-12, atol=1e-12)


def test_circle_with_an_uncertain_gain_holds_up_to_the_upper_end():
    # Re{1 + k g b / (e^jw - a)} is smallest at w = pi: 1 - k g b / (1 + a); for g up to hi the
    # robust circle limit is k = (1 + a) / (b hi) (the nominal g alone would allow more)
    a, b, lo, hi = 0.6, 0.25, 0.5, 1.5
    G = _loop(a, b, lo, hi)
    k_true = (1 + a) / (b * hi)
    one = Multiplier(1.0, np.zeros(1), np.zeros(1))
    ok = robust_fdi(G, one, 0.98 * k_true)
    assert ok.proved and ok.level < 1
    assert check_fdi(G, one, 0.98 * k_true, ok.coverage)
    # the middle gain's circle limit is (1 + a) / (b (lo + hi) / 2) = 1.5 k_true: refused above k_true
    bad = robust_fdi(G, one, 1.02 * k_true)
    assert not bad.proved
    # a cover for the smaller slope is no proof for the larger one
    assert not check_fdi(G, one, 1.02 * k_true, ok.coverage)


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_multiplier_with_taps_decided_on_the_right_side(scale):
    # a second-order loop with an uncertain gain and an odd-class multiplier with both kinds of
    # taps: the exact worst case over the gain is at an end (the condition is affine in g)
    a, b, lo, hi = 0.8, 0.2, 0.7, 1.3
    G = ureal("g", 1.0, range=(lo, hi)) * tf([b, 0.0], [1.0, -1.6 * a, a * a], 1)
    M = Multiplier(1.0, np.array([0.4, 0.1]), np.array([0.2, 0.05]))
    w = np.linspace(0.0, math.pi, 200001)
    z = np.exp(1j * w)
    G0 = b * z / (z * z - 1.6 * a * z + a * a)
    worst = lambda k: min(float(np.min(np.real(M.response(w) * (1 + k * g * G0)))) for g in (lo, hi))
    # the largest k with the condition: bisection on the exact (dense) worst case
    k_lo, k_hi = 1e-3, 1e3
    for _ in range(80):
        mid = math.sqrt(k_lo * k_hi)
        k_lo, k_hi = (mid, k_hi) if worst(mid) > 0 else (k_lo, mid)
    res = robust_fdi(G, M, scale * k_lo)
    assert res.proved == (scale < 1)
    if res.proved:
        assert check_fdi(G, M, scale * k_lo, res.coverage)


def test_tampered_cover_is_refused():
    a, b, lo, hi = 0.6, 0.25, 0.5, 1.5
    G = _loop(a, b, lo, hi)
    one = Multiplier(1.0, np.zeros(1), np.zeros(1))
    k = 0.9 * (1 + a) / (b * hi)
    res = robust_fdi(G, one, k)
    assert res.proved
    import copy

    cov = copy.deepcopy(res.coverage)
    ivs = sorted(cov.intervals, key=lambda iv: iv.omega)
    cov.intervals = ivs[:len(ivs) // 3] + ivs[2 * len(ivs) // 3:]   # a gap
    assert not check_fdi(G, one, k, cov)
    cov = copy.deepcopy(res.coverage)
    cov.skew = 0.5 * cov.skew                                       # a lower worst case claimed
    assert not check_fdi(G, one, k, cov)
    cov = copy.deepcopy(res.coverage)
    for iv in cov.intervals:
        iv.radius *= 3                                            # widened intervals
    assert not check_fdi(G, one, k, cov)
    # another multiplier (taps pushing the condition over) is not proved by this cover
    other = Multiplier(1.0, np.array([0.9]), np.zeros(1))
    assert not check_fdi(G, other, k, res.coverage)


def test_fdi_system_refuses_bad_input():
    from qcar.robust import UncertainError

    one = Multiplier(1.0, np.zeros(1), np.zeros(1))
    with pytest.raises(UncertainError, match="discrete"):
        fdi_system(ureal("g", 1.0) * tf([1.0], [1.0, 1.0]), one, 1.0)
    with pytest.raises(UncertainError, match="slope"):
        fdi_system(_loop(0.5, 1.0, 0.5, 1.0), one, math.inf)

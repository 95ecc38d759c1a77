"""Frequency sweeps: narrow peaks are found, every input kind works, progress is reported."""
import control as ct
import numpy as np
import pytest

from qcar.robust import mu_sweep, mussv


def test_sweep_finds_a_narrow_resonance_peak():
    zeta = 1e-3  # |M(jw)| peaks at 1/(2 zeta sqrt(1 - zeta^2)) ~ 500, half-width ~ 1e-3 rad/s
    M = ct.tf(1, [1, 2 * zeta, 1])
    coarse = np.geomspace(0.1, 10, 20)  # misses the peak by far
    assert np.max(np.abs(M(1j * coarse))) < 10
    sw = mu_sweep(M, [[1, 0]], coarse)
    truth = 1 / (2 * zeta * np.sqrt(1 - zeta**2))
    assert sw.peak_upper == pytest.approx(truth, rel=1e-3)
    assert sw.peak_lower == pytest.approx(truth, rel=1e-3)
    assert sw.peak_frequency == pytest.approx(np.sqrt(1 - 2 * zeta**2), rel=1e-4)
    assert np.all(sw.upper >= np.nan_to_num(sw.lower) * (1 - 1e-12))
    assert np.all(np.diff(sw.omega) > 0)


def test_sweep_over_statespace_tf_and_frd_agree_with_pointwise_mussv():
    np.random.seed(0)     # ct.rss draws from numpy's global generator: the same systems every run
    sys = ct.rss(4, 3, 3, strictly_proper=False)
    blk = [[-1, 0], [1, 0], [1, 1]]
    w = np.array([0.1, 1.0, 10.0])
    frd = ct.frd(np.asarray(sys(1j * w, squeeze=False)), w)
    sw = mu_sweep(frd, blk, lower=True)
    np.testing.assert_array_equal(sw.omega, w)
    for k, wk in enumerate(w):
        one = mussv(np.asarray(sys(1j * wk)), blk)
        assert sw.upper[k] == pytest.approx(one.upper, rel=2e-3)
        assert sw.lower[k] <= sw.upper[k] * (1 + 1e-12)
    tf = ct.tf(ct.rss(2, 1, 1))
    swt = mu_sweep(tf, [[1, 0]], np.geomspace(0.01, 100, 30))
    grid = np.geomspace(0.01, 100, 3000)
    assert swt.peak_upper >= 0.999 * np.max(np.abs(tf(1j * grid)))


def test_refinement_looks_on_both_sides_of_a_grid_point_between_its_neighbours():
    """A peak right of a grid point that is the geometric midpoint of its neighbours: the first
    refinement round re-creates that point (equal but for rounding); it must not become its own
    neighbour and stop the search on that side (the sweep once stopped at 1.3806 here)."""
    tf = ct.tf([-1.4112107, -59.23060307], [1, 4.36367387, 106.41150897])
    grid = np.geomspace(0.01, 100, 30)
    sw = mu_sweep(tf, [[1, 0]], grid)
    dense = np.geomspace(9, 11, 200001)
    truth = np.max(np.abs(tf(1j * dense)))          # 1.38291 at 9.87 rad/s, between grid points
    assert np.max(np.abs(tf(1j * grid))) < 0.999 * truth
    assert sw.peak_upper == pytest.approx(truth, rel=1e-6)
    assert np.all(np.diff(sw.omega) > 1e-9 * sw.omega[1:])


def test_sweep_progress_callback_and_errors():
    calls = []
    sys = ct.tf(1, [1, 1])
    mu_sweep(sys, [[1, 0]], np.geomspace(0.1, 10, 5), progress=lambda i, n: calls.append((i, n)))
    assert calls and calls[-1][0] == calls[-1][1]
    with pytest.raises(ValueError, match="omega"):
        mu_sweep(sys, [[1, 0]], [-1.0, 1.0])
    with pytest.raises(ValueError, match="omega is required"):
        mu_sweep(lambda w: np.ones((len(w), 1, 1)), [[1, 0]])

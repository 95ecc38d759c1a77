"""mussv's invariances: mu(T M T^-1) = mu(M) for T commuting with the structure, mu(cM) = |c| mu(M)."""
import numpy as np
import pytest

from qcar.robust import mussv
from qcar.robust.mu import check_upper_bound, verify_delta

REPEATED_REAL = [[-2, 0], [-2, 0]]


def _problem(seed):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((4, 4)) + 0.3j * rng.standard_normal((4, 4))


def _assert_repeated_real(Delta, lower):
    """Delta = diag(d1 I2, d2 I2), real, ||Delta|| = 1 / lower: a member of the structure."""
    d = np.diag(Delta)
    assert np.allclose(Delta, np.diag(d), atol=1e-12 * np.abs(d).max())
    assert np.allclose(d.imag, 0, atol=1e-12 * np.abs(d).max())
    assert d[0] == pytest.approx(d[1], rel=1e-9) and d[2] == pytest.approx(d[3], rel=1e-9)
    assert np.linalg.norm(Delta, 2) == pytest.approx(1 / lower, rel=1e-9)


# seeds where the search in M's own coordinates found 0.45 and 0.97 on M but 0 on T M T^-1
@pytest.mark.parametrize("seed", [17, 19])
def test_lower_bound_invariant_under_full_similarity_on_repeated_blocks(seed):
    M = _problem(seed)
    # block diagonal, full 2x2 blocks on the repeated scalars (so T Delta = Delta T), cond ~1e6
    T = np.array([[1, 1e3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1e3, 1]], complex)
    Mt = T @ M @ np.linalg.inv(T)
    r, rt = mussv(M, REPEATED_REAL), mussv(Mt, REPEATED_REAL)
    assert r.lower > 0.4
    assert rt.lower == pytest.approx(r.lower, rel=1e-2)
    assert verify_delta(Mt, rt.delta)  # det(I - M' Delta) = 0 on the transformed matrix itself
    _assert_repeated_real(rt.delta, rt.lower)
    assert rt.lower <= rt.upper and check_upper_bound(Mt, REPEATED_REAL, rt.upper * (1 + 1e-6), rt.scalings)[0]


@pytest.mark.parametrize("c", [2.0**664, 2.0**-664])
def test_exact_power_of_two_scaling_gives_bit_identical_bounds(c):
    M = _problem(3)
    r, rc = mussv(M, REPEATED_REAL), mussv(c * M, REPEATED_REAL)
    assert rc.upper == r.upper * c and rc.lower == r.lower * c
    assert np.array_equal(rc.delta, r.delta / c)


@pytest.mark.parametrize("c", [1e200, 1e-200])
@pytest.mark.parametrize("blk", [REPEATED_REAL, [[1, 1], [-1, 0], [2, 0]]])
def test_extreme_scalings(c, blk):
    """1e200 * M used to raise LinAlgError (M^H M overflows).  The lower bound is a verified
    Delta, so it scales to rounding; the upper bound is an optimiser's stopping point (it moves
    by ~5e-4 under any rescaling, e.g. by 3), so it is held to that and to its certificate."""
    M = _problem(3)
    r, rc = mussv(M, blk), mussv(c * M, blk)
    assert rc.lower == pytest.approx(r.lower * c, rel=1e-9)
    assert rc.upper == pytest.approx(r.upper * c, rel=2e-3)
    assert verify_delta(c * M, rc.delta)
    assert check_upper_bound(c * M, blk, rc.upper * (1 + 1e-6), rc.scalings)[0]

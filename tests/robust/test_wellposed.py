"""Well-posedness is decided by the loops that exist, not by a condition number (issue 11, item 4)."""
import control as ct
import numpy as np
import pytest

from qcar.robust import IllPosedError, append, feedback, inv, parallel, series, ureal

P = ct.tf(1, [1, 3, 3, 1])
C = 100 * ct.tf([1, 1], [0.001, 1]) ** 3  # biproper, D = 1e11


def value(g, w):
    """A transfer function evaluated from its polynomials (no realisation involved)."""
    return np.polyval(g.num[0][0], 1j * w) / np.polyval(g.den[0][0], 1j * w)


@pytest.mark.parametrize("gain", [5e5, 1e6, 1e12])
def test_series_with_a_large_static_gain(gain):
    s = ureal("k", 1, percent=20) * ct.ss([], [], [], [[gain]])
    assert s.evaluate({"k": 1.1})[0, 0] == pytest.approx(1.1 * gain, rel=1e-12)


@pytest.mark.parametrize("build, combine", [
    (lambda k: k * P * C, lambda p, c: p * c),
    (lambda k: C * (k * P), lambda p, c: p * c),
    (lambda k: series(C, k * P), lambda p, c: p * c),
    (lambda k: parallel(k * P, C), lambda p, c: p + c),
])
def test_series_and_parallel_with_feedthrough_1e11_never_raise(build, combine):
    ev = build(ureal("k", 1, percent=20)).evaluate({"k": 1.1})
    for w in (0.1, 1.0, 10.0, 1e3):
        assert complex(ev(1j * w)) == pytest.approx(combine(1.1 * value(P, w), value(C, w)), rel=1e-6)


def test_inverse_of_badly_scaled_diagonal():
    k = ureal("k", 1, percent=20)
    x = inv(append(1e-7 * k, 1e7 * k)).evaluate({"k": 0.9})
    assert np.allclose(np.diag(x), [1 / 0.9e-7, 1 / 0.9e7], rtol=1e-12) and x[0, 1] == x[1, 0] == 0


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_a_real_unit_gain_loop_raises_at_every_scale(scale):
    k = ureal("k", 1, percent=20)
    with pytest.raises(IllPosedError):
        feedback(scale * k, 1 / scale, sign=1)  # loop gain k = 1 at the nominal: 1 - 1 = 0
    with pytest.raises(IllPosedError):
        feedback(ct.ss([], [], [], [[scale, 0], [0, 1]]), ct.ss([], [], [], [[0, 1], [1 / scale, 0]]), sign=1)


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_a_loop_near_unit_gain_is_well_posed_at_every_scale(scale):
    k = ureal("k", 1, percent=20)
    f = feedback(scale * 1e6 * k, 0.999e-6 / scale, sign=1)  # loop gain 0.999
    assert f.evaluate({"k": 1.0})[0, 0] == pytest.approx(scale * 1e6 / (1 - 0.999), rel=1e-9)

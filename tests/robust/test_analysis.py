"""robstab / wcgain / skew mu against published values and brute force."""
import control as ct
import numpy as np
import pytest

from qcar.robust import UncertainError, feedback, robstab, skew_mussv, ucomplex, ultidyn, ureal, wcgain

s = ct.tf("s")


def max_real_pole(sys):
    return np.max(np.linalg.eigvals(sys.A).real)


def test_robstab_robustandoptimalcontrol_jl_case():
    """RobustAndOptimalControl.jl's test: margin ~ 0.84 for P = (1 + 0.2 d)/(s^2 + 0.2 s + 1)."""
    d = ucomplex("d", 0.0, radius=1.0)
    P = (1 + 0.2 * d) * ct.tf(1, [1, 0.2, 1])
    K = 1 + 2 / s + 0.9 * s / (0.1 * s + 1)
    m = robstab(feedback(P * K, 1))
    assert m.nominally_stable
    assert m.lower == pytest.approx(0.84, abs=0.01)
    assert m.upper >= m.lower and m.upper <= m.lower * 1.02
    assert abs(m.destabilizing["d"]) == pytest.approx(m.upper, rel=1e-6)
    assert m.verified and abs(m.max_real_pole) < 1e-6


def test_robstab_peak_at_infinite_frequency_reports_checkable_values():
    """|T(jw)| = |0.5 + 0.9 jw| / |1 + jw| rises to 0.9 as w -> inf: the margin is 1/0.9
    exactly (a pole escaping to infinity).  The destabilising value must still be reported,
    at a finite frequency, and put a pole on the imaginary axis there."""
    d = ucomplex("d", 0.0, radius=1.0)
    T = (0.9 * s + 0.5) / (s + 1)
    sys = feedback(ct.tf(1, 1), T * d)
    m = robstab(sys, guarantee=False)  # the gridded bounds: exact here
    assert m.lower == pytest.approx(1 / 0.9, rel=1e-6)
    proved = robstab(sys)  # proved on [0, inf] at the peak plus the interval margin 1e-3
    assert 1 / 0.9 / (1 + 1.001e-3) <= proved.lower <= 1 / 0.9 and proved.guarantee == "whole frequency axis"
    assert proved.upper == pytest.approx(m.upper, rel=1e-12)
    assert m.upper == pytest.approx(1 / 0.9, rel=1e-6)
    assert np.isfinite(m.critical_frequency) and m.critical_frequency > 100
    w = m.critical_frequency
    t = (0.9j * w + 0.5) / (1j * w + 1)
    assert m.destabilizing["d"] == pytest.approx(-1 / t, rel=1e-6)  # 1 + T(jw) d = 0
    assert m.verified and abs(m.max_real_pole) < 1e-6 * w


def _pi_loop():
    """Plant 1/(s^2 + c s + k) under PI control Kp + Ki/s: stable iff c (k + Kp) > Ki."""
    c = ureal("c", 1.0, percent=50)
    k = ureal("k", 2.0, range=(1.5, 3.0))  # asymmetric range: linear-fractional normalisation
    Kp, Ki = 1.0, 2.0
    G = feedback(ct.tf(1, [1, 0]) * feedback(ct.tf(1, [1, 0]), c), k)  # 1/(s^2 + c s + k)
    return feedback(G * (Kp + Ki / s), 1), (Kp, Ki)


def brute_force_margin(Kp, Ki):
    """Smallest box size a such that some |dc|, |dk| <= a makes c (k + Kp) <= Ki
    (Routh-Hurwitz for s^3 + c s^2 + (k + Kp) s + Ki), with the normalisations of the spec:
    c = 1 + 0.5 dc, k = 2 + a_k dk / (1 - b_k dk) (maps -1, 0, 1 to 1.5, 2, 3)."""
    h, l = 1.0, 0.5
    ak, bk = 2 * h * l / (h + l), (h - l) / (h + l)
    for a in np.linspace(0.0, 1.5, 15001):
        # on the box of size a the product c (k + Kp) is smallest at dc = dk = -a (monotone)
        c, k = 1 - 0.5 * a, 2 - ak * a / (1 + bk * a)
        if c * (k + Kp) <= Ki:
            return a, c, k
    raise AssertionError("no destabilising box found")


def test_robstab_matches_brute_force_over_parameter_grid():
    T, (Kp, Ki) = _pi_loop()
    a, c_crit, k_crit = brute_force_margin(Kp, Ki)
    m = robstab(T)
    assert m.lower == pytest.approx(a, abs=2e-3)
    assert m.upper == pytest.approx(a, abs=2e-3)
    assert m.destabilizing["c"] == pytest.approx(c_crit, abs=3e-3)
    assert m.destabilizing["k"] == pytest.approx(k_crit, abs=3e-3)
    assert m.verified
    # the system there has a pole on the axis at the critical frequency (w^2 = k + Kp)
    A = T.evaluate(m.destabilizing).A
    lam = np.linalg.eigvals(A)
    assert np.min(np.abs(lam - 1j * m.critical_frequency)) < 1e-3
    assert m.critical_frequency == pytest.approx(np.sqrt(m.destabilizing["k"] + Kp), rel=1e-3)
    # and slightly inside the margin every grid point is stable
    box = 0.995 * m.lower
    h, l = 1.0, 0.5
    ak, bk = 2 * h * l / (h + l), (h - l) / (h + l)
    for dc in np.linspace(-box, box, 9):
        for dk in np.linspace(-box, box, 9):
            vals = {"c": 1 + 0.5 * dc, "k": 2 + ak * dk / (1 - bk * dk)}
            assert max_real_pole(T.evaluate(vals)) < 0


def test_robstab_ultidyn_destabilising_system():
    """Multiplicative dynamic uncertainty: margin = 1 / peak |W T| (small-gain, exact for a
    full complex block), and the returned Delta(s) is a stable system that destabilises."""
    d = ultidyn("d", (1, 1))
    G = ct.tf(4, [1, 1, 4])
    K = ct.tf([1, 1], [1, 3])
    Wt = 0.5
    T = feedback(G * (1 + Wt * d) * K, 1)
    nom = ct.feedback(G * K, 1)
    w = np.linspace(0, 20, 20001)
    peak = np.max(np.abs(np.squeeze(nom(1j * w)))) * Wt
    m = robstab(T)
    assert m.lower == pytest.approx(1 / peak, rel=2e-3)
    assert m.upper == pytest.approx(1 / peak, rel=2e-3)
    D = m.destabilizing["d"]
    assert max_real_pole(D) < 0 if D.nstates else True
    assert m.verified


def test_skew_mu_brute_force():
    """nu = 1 / min |d2| with det(I - M diag(d1, d2)) = 0, d1 real in [-1, 1] (fixed)."""
    rng = np.random.default_rng(5)
    M = rng.standard_normal((2, 2)) + 1j * rng.standard_normal((2, 2))
    M[0, 0] = 0.3  # keep the fixed block alone below 1
    r = skew_mussv(M, [[-1, 0], [1, 0]], [True, False])
    best = 0.0
    for d1 in np.linspace(-1, 1, 20001):
        a = 1 - M[0, 0] * d1  # det = a - d2 (M11 M22 d1 - ... ) : affine in d2
        b = -(M[1, 1] * (1 - M[0, 0] * d1) + M[0, 1] * M[1, 0] * d1)
        best = max(best, abs(b / a))
    assert r.lower <= best * (1 + 1e-6) and r.upper >= best * (1 - 1e-6)
    assert r.upper == pytest.approx(best, rel=5e-3)
    assert r.lower == pytest.approx(best, rel=5e-3)


def test_wcgain_against_brute_force():
    c = ureal("c", 0.4, range=(0.2, 0.6))
    g = ucomplex("g", 1.0, radius=0.5)
    G = feedback(ct.tf(1, [1, 0]) * feedback(ct.tf(1, [1, 0]), c), 1) * g  # g / (s^2 + c s + 1)
    r = wcgain(G)
    w = np.linspace(0, 3, 30001)
    truth = 1.5 * np.max(1 / np.abs(-w**2 + 0.2j * w + 1))
    assert r.lower <= truth * (1 + 1e-6) and r.upper >= truth * (1 - 1e-6)
    assert r.upper == pytest.approx(truth, rel=1e-2)
    assert r.lower == pytest.approx(truth, rel=1e-2)
    assert r.worst["c"] == pytest.approx(0.2, abs=0.02)
    assert abs(r.worst["g"] - 1.0) == pytest.approx(0.5, abs=0.02)


def test_robstab_of_uncertainty_in_no_loop_is_an_infinite_margin_exactly():
    """d * G: the uncertainty only scales the output, so no value of it moves a pole (M11 = 0)."""
    d = ureal("d", 1.0, percent=20)
    G = ct.tf([1.0], [1.0, 1.0])
    for sys in (d * G, d * ct.c2d(G, 0.01)):
        r = robstab(sys)
        assert r.lower == r.upper == float("inf") and r.nominally_stable and r.destabilizing == {}
        assert "no loop" in r.guarantee
    looped = feedback(d * G, 1)                   # the same atom inside a loop: a finite, proved margin
    r = robstab(looped)
    assert np.isfinite(r.lower) and r.guarantee == "whole frequency axis"
    unstable = d * ct.tf([1.0], [1.0, -1.0])
    assert robstab(unstable).lower == 0.0 and not robstab(unstable).nominally_stable


def test_bad_input():
    with pytest.raises(UncertainError, match="no uncertainty"):
        robstab(np.eye(1))
    k = ureal("k", 1.0, percent=10)
    with pytest.raises(UncertainError, match="fixed names"):
        robstab(feedback(k * ct.tf(1, [1, 1]), 1), fixed=["q"])


def test_robstab_skew_keeps_fixed_parameter_in_range():
    """k held in [1.5, 3] (skew mu), only c scales: Routh-Hurwitz gives c (1.5 + 1) = 2 at
    the worst k = 1.5, i.e. c = 0.8 = 1 - 0.5 a, so the margin is a = 0.4 exactly."""
    T, _ = _pi_loop()
    m = robstab(T, fixed=["k"])
    assert m.lower == pytest.approx(0.4, rel=5e-3)
    assert m.upper == pytest.approx(0.4, rel=5e-3)
    assert m.destabilizing["k"] == pytest.approx(1.5, abs=5e-3)
    assert m.destabilizing["c"] == pytest.approx(0.8, abs=5e-3)
    assert m.verified

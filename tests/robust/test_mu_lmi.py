"""The C++ engine's D-G LMI solver (method of centres, cpp/src/mu_lmi.cpp; issue 11, the
per-evaluation target) on the rig's 5x5 mixed problem: never looser than the BFGS optimiser it
replaces (beyond 0.1 %), as tight as cvxpy's LMI, always certified, and sound whatever it returns."""
import numpy as np
import pytest

import qcar
from qcar import uncertainty as U
from qcar.robust import _mu, mussv
from qcar.robust.frequency import freq_resp, lft_matrices
from qcar.robust.mu import check_upper_bound
from qcar.robust.mu import upper as upper_mod
from qcar.robust.mu.structure import BlockStructure


@pytest.fixture(scope="module")
def rig():
    """The closed loop of `qcar mu --gain -7000 --mass 45:125` at 8 frequencies over 1..3000 rad/s."""
    p = qcar.Params.testrig()
    spec = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.0, eta_d=0.0, input_unc=0.05)
    cl = U.rs_setup(p, U.plant_lfr(p, spec, "reduced"), spec, -7000.0)
    A, B, C, D, blk, names, nw, nz, dt, atoms = lft_matrices(cl)
    return freq_resp(A, B[:, :nw], C[:nz], D[:nz, :nw], np.geomspace(1.0, 3000.0, 8), 0), blk


def bfgs_only(monkeypatch):
    """The C++ engine as it was before the LMI solver: BFGS stages only."""
    monkeypatch.setattr(upper_mod, "_LMI_MAX", 0)
    monkeypatch.setitem(upper_mod._RERUN_RTOL, "cpp", upper_mod._RERUN_RTOL["python"])


def certified(M, blk, res):
    return check_upper_bound(M, blk, res.upper * (1 + 1e-9) + 1e-14, res.scalings)[0]


def test_the_lmi_bound_is_never_looser_than_bfgs_and_certified(rig, monkeypatch):
    Ms, blk = rig
    new = [mussv(M, blk, lower=False, engine="cpp") for M in Ms]
    ref = [mussv(M, blk, lower=False, engine="python").upper for M in Ms]
    with monkeypatch.context() as m:
        bfgs_only(m)
        old = [mussv(M, blk, lower=False, engine="cpp").upper for M in Ms]
    for M, r in zip(Ms, new):
        assert certified(M, blk, r)
    up = np.array([r.upper for r in new])
    assert np.all(up <= np.array(old) * (1 + 1e-3))  # the 0.1 %, at every frequency
    assert np.all(up <= np.array(ref) * (1 + 1e-3))  # and against the pure-Python reference
    assert np.median(up / np.array(old)) < 1 - 1e-3  # tighter, typically (the optimal D-G bound)
    # upper bounds alone are solved in Osborne's frame first (_upper_in_frame's osborne_first), with
    # the lower bound in the rotated frame: where the LMI converges the optimum is the same
    rotated = np.array([mussv(M, blk, engine="cpp").upper for M in Ms[:6]])
    np.testing.assert_allclose(up[:6], rotated, rtol=1e-3)


def test_upper_bounds_alone_skip_the_frame_rotation_where_the_lmi_converges(rig, monkeypatch):
    """osborne_first: the rotated frame is computed only where the LMI in Osborne's frame did not
    converge (the highest frequencies here) and for lower bounds."""
    Ms, blk = rig
    calls = []
    real = upper_mod.block_frame

    def counting(*args, **kw):
        calls.append(kw.get("full", True))
        return real(*args, **kw)

    monkeypatch.setattr(upper_mod, "block_frame", counting)
    for M in Ms[:4]:
        mussv(M, blk, lower=False, engine="cpp")
    assert calls == [False] * 4
    calls.clear()  # where the LMI does not converge (the highest frequencies), the rotated frame decides
    for M in Ms[6:]:
        mussv(M, blk, lower=False, engine="cpp")
    assert True in calls
    calls.clear()
    mussv(Ms[0], blk, engine="cpp")
    assert calls[0] is True
    # a screening bound (a few iterations, mu_sweep's ladder) stays in Osborne's frame too: still certified
    calls.clear()
    quick = mussv(Ms[:4], blk, lower=False, engine="cpp", maxiter=upper_mod._ROTATE_MIN_MAXITER - 1)
    assert calls == [False] * 4
    for k, M in enumerate(Ms[:4]):
        sc = type(quick.scalings)(quick.scalings.D_l[k], quick.scalings.D_r[k], quick.scalings.G[k])
        assert check_upper_bound(M, blk, quick.upper[k] * (1 + 1e-9) + 1e-14, sc)[0]


def test_the_lmi_bound_is_cvxpys_optimum(rig):
    """cvxpy's bisection (rtol 1e-3) on the same D-G LMI, solved on the balanced frame (cvxpy fails
    on the unbalanced matrices): up to 300 rad/s the two optima agree within cvxpy's tolerance.
    At 956 rad/s (a bound 1/100 of the peak's) cvxpy (Clarabel) is not accurate: it reports
    0.01114 (0.01121 at rtol 1e-3), while our bound, 0.0110939, is certified and equals the verified
    lower bound (a destabilising Delta) to 1e-5, so it is mu itself and the LMI's optimum."""
    pytest.importorskip("cvxpy")
    from qcar.robust import lmi_upper_bound

    Ms, blk = rig
    st = BlockStructure(blk)
    Mp = st.pad(Ms[:7:2])
    logd = upper_mod.osborne(Mp, st)
    for k, (M, Mfull, x) in enumerate(zip(Mp, Ms[:7:2], logd)):
        Mb = upper_mod.block_frame(M, st, x)[2]
        ours = mussv(Mfull, blk, lower=False, engine="cpp")  # (Osborne's frame first)
        lower = mussv(Mfull, blk, engine="cpp").lower  # (a verified destabilising Delta's)
        assert certified(Mfull, blk, ours) and lower <= ours.upper
        if k < 3:
            lmi = lmi_upper_bound(Mb, blk, rtol=1e-3)[0]
            assert lmi * (1 - 2e-3) <= ours.upper <= lmi * (1 + 1e-3)  # (within cvxpy's tolerance)
        else:
            assert ours.upper <= lower * (1 + 1e-4)  # (mu itself: nothing can be below it)
            assert ours.upper <= mussv(Mfull, blk, lower=False, engine="python").upper * (1 + 1e-3)


@pytest.mark.parametrize("lower", [True, False])
def test_a_wrong_lmi_result_cannot_make_the_bound_unsound(rig, broken_core, lower):
    """The bound is numpy's lambda_max at whatever the LMI solver returns, even when it claims
    convergence: garbage parameters give a looser bound, still certified (in the rotated frame,
    and in Osborne's frame, where an upper bound alone accepts a converged LMI at once)."""
    Ms, blk = rig
    truth = [mussv(M, blk, engine="python") for M in Ms[::3]]
    rng = np.random.default_rng(1)

    def mu_upper_lmi(M, blocks, x0, **options):
        return -1.0, x0 + 0.05 * rng.standard_normal(len(x0)), 1, True, False  # "converged", at 0

    broken_core("mu_upper_lmi", mu_upper_lmi)
    looser = 0
    for M, t in zip(Ms[::3], truth):
        res = mussv(M, blk, engine="cpp", lower=lower)
        assert certified(M, blk, res)
        assert res.upper >= t.lower * (1 - 1e-9)
        looser += res.upper > t.upper * (1 + 1e-3)
    assert looser > 0  # (the garbage was used, not silently replaced)


def test_where_the_lmi_does_not_converge_bfgs_decides():
    """A nearly real scalar (mu = 0: the optimal G ~ 1e9 lies beyond the solver's G barrier): the
    LMI stops unconverged and the BFGS stages give the bound, as before."""
    M = np.array([[1.0 + 1e-6j]])
    st = BlockStructure([[-1, 0]])
    prob = upper_mod._Upper(st.pad(M[None])[0], st)
    _, _, _, converged, _ = _mu.mu_upper_lmi(M=prob.M, blocks=prob.blocks, x0=np.zeros(prob.n), max_newton=300)
    assert not converged
    res = mussv(M, [[-1, 0]], lower=False, engine="cpp")
    ref = mussv(M, [[-1, 0]], lower=False, engine="python")
    assert res.upper <= ref.upper * (1 + 1e-3) + 1e-12
    assert certified(M, [[-1, 0]], res)


def test_scalings_that_are_not_positive_definite_certify_nothing(monkeypatch):
    """The inequality alone can hold with an indefinite D: M = diag(0.5, 2) with two complex
    scalar blocks has mu = 2, yet D = diag(1, -1) gives M^H D M - 1^2 D = diag(-0.75, -3) <= 0,
    a false claim mu <= 1. The positive-definiteness check is what refuses it (it does not
    matter how an optimiser came to such a D: an ill-conditioned frame's T^H T in floating point
    is one way)."""
    M = np.diag([0.5, 2.0]).astype(complex)
    st = BlockStructure([[1, 0], [1, 0]])
    D, G = np.diag([1.0, -1.0]).astype(complex), np.zeros((2, 2), complex)
    assert mussv(M, [[1, 0], [1, 0]]).lower == pytest.approx(2.0)
    assert not upper_mod._certified(M, st, 1.0, D, D, G, pattern=False)
    assert not upper_mod._certified(M, st, 1.0, D, D, G)                 # (the public check's path)
    with monkeypatch.context() as m:                                     # the inequality alone passes it
        m.setattr(upper_mod, "_positive_definite", lambda *Ds: True)
        assert upper_mod._certified(M, st, 1.0, D, D, G, pattern=False)


def test_rotated_frame_scalings_on_the_paper_lfr_certify_the_bound():
    """On the paper LFR with 40 % strut and 20 % input uncertainty (R = -3000) the interval
    proof's stack of gap midpoints at 8e3..3e5 rad/s, stopped at its target, is where rotated
    frames are ill-conditioned (T^H T with eigenvalues -1e-3 .. 5e14 on some CPUs' kernels): every
    bound returned certifies on M, because scalings that are not positive definite are dropped
    for Osborne's frame.  (Known: where the optimiser's own T is that ill-conditioned in Osborne's
    frame (at 3.4e5 rad/s on one CPU's kernels) the returned D may not be positive definite either; the interval
    proof gives such a point no interval and places others; so a returned bound whose scalings
    are positive definite certifies.)"""
    from qcar.robust.mu.intervals import LFTData

    p = qcar.Params.testrig()
    spec = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.4, eta_d=0.4, input_unc=0.2)
    cl = U.rs_setup(p, U.plant_lfr(p, spec, "paper"), spec, -3000.0)
    A, B, C, D, blk, names, nw, nz, dt, atoms = lft_matrices(cl)
    ws = [8442.273986536587, 8953.981369692336, 11811.896590566896, 15616.524751503792, 24315.372274963673,
          28549.130745281323, 49127.25415811206, 67634.7943947767, 94269.92992699813, 113320.32831819021,
          145230.3684925332, 213575.25260870054, 283772.8781066964, 344529.9519631226]
    Ms = LFTData(A, B[:, :nw], C[:nz], D[:nz, :nw]).responses(ws)
    res = mussv(Ms, blk, lower=False, engine="cpp", target=0.7286491263083564)
    uncertified = [k for k in range(len(Ms))
                   if not check_upper_bound(Ms[k], blk, res.upper[k] * (1 + 1e-9) + 1e-14,
                                            type(res.scalings)(res.scalings.D_l[k], res.scalings.D_r[k],
                                                               res.scalings.G[k]))[0]]
    not_pd = [k for k in range(len(Ms)) if min(np.linalg.eigvalsh(res.scalings.D_l[k])[0],
                                               np.linalg.eigvalsh(res.scalings.D_r[k])[0]) <= 0]
    assert set(uncertified) <= set(not_pd), (uncertified, not_pd)   # (only the Osborne-frame case)

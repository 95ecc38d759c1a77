"""The friction test proved over a payload sub-range (qcar.uncertainty.friction_cover): the
uncertain loop against friction_loop (the independent construction) at the nominal values, and a
gain that the middle mass's test passes but an end of the range fails refused by the cover, where
testing at the middle alone would pass it."""
from __future__ import annotations

import copy

import numpy as np
import pytest

pytest.importorskip("cvxpy")

from qcar.robust.absstab import Multiplier  # noqa: E402
from qcar.robust.frequency import freq_resp  # noqa: E402
from qcar.uncertainty import UncertaintySpec, point_lfr  # noqa: E402
from qcar.uncertainty.friction_absstab import STEPS, friction_loop, friction_test  # noqa: E402
from qcar.uncertainty.friction_cover import (  # noqa: E402
    LOOP_OUTPUTS,
    check_covered,
    cover_spec,
    covered_test,
    uncertain_friction_loop,
)

H = 1e-3 / STEPS


def _response(G, w):
    A, B, C, D = (np.asarray(x, float) for x in (G.A, G.B, G.C, G.D))
    return freq_resp(A, B, C, D, w, H)[:, 0, 0]


def test_uncertain_loop_at_nominal_is_friction_loop(rig):
    # the exact linearisation at 105 kg with the strut band and the input uncertainty as atoms: at
    # their nominal values the loop is friction_loop's, built by python-control from jacobian()
    spec = UncertaintySpec(m_range=(104.5, 105.5), eta_c=0.4, eta_d=0.4, input_unc=0.05)
    plant = point_lfr(rig, cover_spec(spec), 105.0, outputs=LOOP_OUTPUTS, inputs=("F_act",))
    G = uncertain_friction_loop(rig, spec, -8000.0, plant=plant)
    assert set(G.uncertainty) == {"delta_c", "delta_d", "Delta_act"}
    w = np.geomspace(1.0, 0.99 * np.pi / H, 80)
    a, b = _response(G.nominal, w), _response(friction_loop(rig, 105.0, -8000.0, h=H), w)
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-9
    # the reduced LFR over a sub-range at its middle (delta_TP = 0): the fit's error only
    G = uncertain_friction_loop(rig, spec, -8000.0)
    assert "delta_TP" in G.uncertainty
    a = _response(G.evaluate({"delta_TP": 0.0, "delta_c": 0.0, "delta_d": 0.0, "Delta_act": np.zeros((1, 1))}), w)
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-6


def test_a_gain_an_end_of_the_range_fails_is_refused_by_the_cover(rig):
    # nominal rig (no band, no input uncertainty) so that the mass alone decides; circle
    # multiplier (M = 1) so that the nominal tests are cheap.  R passes the circle test at the
    # middle mass 55 kg and fails it at 45 kg: the cover over 45:65 must refuse it.
    R = -7000.0
    assert friction_test(rig, 55.0, R, "circle").stable
    assert not friction_test(rig, 45.0, R, "circle").stable
    spec = UncertaintySpec(m_range=(45.0, 65.0), eta_c=0.0, eta_d=0.0, input_unc=0.0)
    wide = covered_test(rig, spec, R, criterion="circle")
    assert wide.multiplier is not None and not wide.stable
    # the loop itself is stable over the range (45 kg's linear limit is beyond R): the frequency
    # condition is what fails, at the light end that the middle's test does not see
    assert wide.stability_margin > 1 and wide.fdi is not None and not wide.fdi.proved
    # over a narrow range around the middle the same gain is covered, and its proofs re-check
    narrow = covered_test(rig, spec.replace(m_range=(54.5, 55.5)), R, criterion="circle")
    assert narrow.stable
    got = narrow.summary()
    assert got["covered_kg"] == [54.5, 55.5] and got["fdi_level"] < 1 and got["stability_margin"] > 1
    assert "no strut band" in got["proves"] and "no input uncertainty" in got["proves"]
    s = spec.replace(m_range=(54.5, 55.5))
    assert check_covered(rig, s, R, narrow.multiplier, narrow.fdi.coverage, narrow.stability) == []
    # ... but not for another gain, another range, or a tampered level
    assert check_covered(rig, s, R - 400.0, narrow.multiplier, narrow.fdi.coverage, narrow.stability)
    assert check_covered(rig, spec, R, narrow.multiplier, narrow.fdi.coverage, narrow.stability)
    cov = copy.deepcopy(narrow.fdi.coverage)
    cov.skew *= 0.5
    assert check_covered(rig, s, R, narrow.multiplier, cov, narrow.stability)
    bad = Multiplier(1.0, np.array([0.6]), np.array([0.6]))       # outside the class
    assert any("taps" in x for x in check_covered(rig, s, R, bad, narrow.fdi.coverage, narrow.stability))


def test_the_spec_names_the_covered_test_and_keeps_the_gridded_name():
    from qcar import uncertainty as U

    spec = U.UncertaintySpec(m_range=(104.5, 105.5), friction=True, friction_test="zames-falb-covered")
    claims = spec.to_claims()
    assert claims["friction"] == f"{U.FRICTION_MODEL}+zames-falb-covered"
    assert U.UncertaintySpec.from_claims(claims) == spec
    old = {**claims, "friction": f"{U.FRICTION_MODEL}+zames-falb-gridded"}
    assert U.UncertaintySpec.from_claims(old).friction_test == "zames-falb"
    with pytest.raises(U.UncertaintyError, match="friction_test"):
        spec.replace(friction=False).validate()


def test_a_stability_margin_proved_on_the_grid_only_is_no_proof(monkeypatch):
    """robstab's margin counts only with its whole-circle proof: the same real analysis with the
    proof switched off (a grid-only result, as a proof that ran out of budget returns) gives no
    margin, so the covered test cannot call the loop robustly stable on grid evidence."""
    import control as ct

    from qcar.robust import feedback, robstab, ureal
    from qcar.uncertainty import friction_cover

    # pole at 0.5 - 0.1 g for g in [0.4, 0.6]: stable for every g (margin > 1)
    G = feedback(ureal("g", 0.5, percent=20) * ct.tf([0.1], [1, -0.5], H), 1)
    proved, res = friction_cover._stability_margin(G, H)
    assert res.coverage is not None and proved > 1
    monkeypatch.setattr(friction_cover, "robstab", lambda *a, **kw: robstab(*a, **kw, guarantee=False))
    grid_only, res = friction_cover._stability_margin(G, H)
    assert res.guarantee == "grid points only" and res.lower > 1   # the grid alone would say stable
    assert np.isnan(grid_only)

"""The strut friction's absolute-stability test on the rig (qcar.uncertainty.friction_absstab): the loop the
friction sees, cross-checked between its two discretisations and against the added-damping
counterexample; a certified gain well inside, a refused one beyond the Aizerman bound."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cvxpy")

from qcar.plant.params import ParamsError  # noqa: E402
from qcar.robust.absstab import linear_gain_limit  # noqa: E402
from qcar.uncertainty.friction_absstab import (  # noqa: E402
    STEPS,
    added_damping_limit,
    coulomb_slope,
    friction_loop,
    friction_test,
    linear_limit,
)


def _stable(G):
    return bool(np.max(np.abs(np.linalg.eigvals(np.asarray(G.A)))) < 1.0)


def test_the_two_discretisations_agree_on_the_linear_limit(rig):
    exact = linear_limit(rig, 105.0, tol=10.0)                       # sampled exactly at Ts
    # the fast loop (friction at Ts/STEPS, digital loop as its 1.5 Ts delay)
    lo, hi = -30000.0, 0.0
    while hi - lo > 10.0:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _stable(friction_loop(rig, 105.0, mid, h=1e-3 / STEPS)) else (mid, hi)
    fast = hi
    assert exact < -10000
    assert fast == pytest.approx(exact, rel=0.01)


def test_passive_loop_is_positive_real_enough_and_viscous_damping_is_a_member(rig):
    # R = 0: the rig is passive from strut force to strut velocity up to the held friction's
    # sampling, so the circle criterion with the Coulomb slope must hold
    v = friction_test(rig, 105.0, 0.0, "circle")
    assert v.stable
    # the held friction's own limit on the added damping lies above the Coulomb slope
    G = friction_loop(rig, 105.0, 0.0, h=1e-3 / STEPS)
    assert linear_gain_limit(G, 10 * coulomb_slope(rig)) > coulomb_slope(rig)


def test_a_gain_beyond_the_added_damping_bound_is_refused(rig):
    aiz = added_damping_limit(rig, 105.0, tol=50.0)
    assert -15000 < aiz < -11000
    R = aiz - 300.0
    G = friction_loop(rig, 105.0, R, h=1e-3 / STEPS)
    assert _stable(G)                                    # the friction-free loop is still stable
    assert linear_gain_limit(G, coulomb_slope(rig)) is not None   # a damping in [0, k] is not
    assert not friction_test(rig, 105.0, R, "zames-falb", order=2).stable


def test_bad_input_names_the_field(rig):
    with pytest.raises(ParamsError, match="friction.model"):
        friction_test(rig.replace(**{"friction.model": "lugre"}), 105.0, -1000.0)
    with pytest.raises(ParamsError, match="friction step"):
        friction_loop(rig, 105.0, -1000.0, h=3e-4)
    with pytest.raises(ParamsError, match="gain R"):
        friction_loop(rig, 105.0, float("nan"))


def test_the_spec_names_the_test_in_the_claims_and_reads_it_back():
    from qcar import uncertainty as U

    spec = U.UncertaintySpec(m_range=(104.5, 105.5), friction=True, friction_test="zames-falb")
    claims = spec.to_claims()
    assert claims["friction"] == f"{U.FRICTION_MODEL}+zames-falb-gridded"
    assert U.UncertaintySpec.from_claims(claims) == spec
    with pytest.raises(U.UncertaintyError, match="friction_test"):
        spec.replace(friction=False).validate()
    with pytest.raises(U.UncertaintyError, match="friction_test"):
        spec.replace(friction_test="popov").validate()
    with pytest.raises(U.UncertaintyError, match="allowed are"):   # the screening without the disc
        U.UncertaintySpec.from_claims({**claims, "friction": "strut-damping-screening"})


def test_the_test_judges_velocity_feedback_only(rig, capsys):
    from pathlib import Path

    from qcar import uncertainty as U
    from qcar.cli.main import main
    from qcar.plant.controllers import DiscreteStateSpace, VelocityFeedback

    spec = U.UncertaintySpec(m_range=(104.5, 105.5), friction=True, friction_test="zames-falb")
    U.check_friction_test(spec, VelocityFeedback(-3000.0))
    ss = DiscreteStateSpace(A=[[0.5]], B=[[1.0]], C=[[-100.0]], D=[[0.0]], inputs=("z_C_dot",))
    with pytest.raises(ParamsError, match="velocity feedback"):
        U.check_friction_test(spec, ss)
    assert U.friction_problems(rig, spec, ss) and "velocity feedback" in U.friction_problems(rig, spec, ss)[0]
    ctrl = Path(__file__).parents[2] / "rig" / "controllers" / "example_ss.toml"
    assert main(["mu", "--controller", str(ctrl), "--friction", "absstab", "--mass", "104.5:105.5"]) == 2
    assert "velocity feedback" in capsys.readouterr().err


def test_the_gridded_test_stops_at_the_first_failing_mass(rig):
    """Beyond the added-damping (Aizerman) bound at every mass of the range, the test fails at the
    first mass it tries (an end) and solves no further LMI."""
    from qcar.uncertainty.friction_absstab import gridded_test

    R = 1.02 * added_damping_limit(rig, 105.0, tol=50.0)
    got = gridded_test(rig, (105.0, 106.0), R, order=1)
    assert not got.stable and len(got.verdicts) == 1 and got.verdicts[0].m_C == 105.0
    assert got.masses == (105.0, 105.5, 106.0) and got.summary()["gridded_at_kg"] == [105.0, 105.5, 106.0]


def test_verification_of_a_gridded_certificate_still_runs_the_gridded_test(rig):
    """A certificate whose claims name the gridded test (zames-falb-gridded) is verified by that
    test: beyond the added-damping bound it fails at the first mass it tries."""
    from qcar import uncertainty as U
    from qcar.plant.controllers import VelocityFeedback

    R = 1.02 * added_damping_limit(rig, 105.0, tol=50.0)
    spec = U.UncertaintySpec(m_range=(105.0, 106.0), friction=True, friction_test="zames-falb")
    got = U.friction_problems(rig, spec, VelocityFeedback(R))
    assert got and "fails at m_C = 105 kg" in got[0]


@pytest.mark.slow
def test_mu_and_certify_with_the_test(rig, tmp_path, capsys):
    """--friction absstab: a gain well inside passes the screening and the friction test covered
    over the range; the certificate names the test and its verification runs it again."""
    import json

    from qcar import certificate
    from qcar.cli.main import main

    assert main(["mu", "--gain", "-6000", "--mass", "104.5:105.5", "--friction", "absstab", "--json"]) == 0
    [got] = json.loads(capsys.readouterr().out)
    ft = got["friction_test"]
    assert got["robustly_stable"] and ft["stable"] and ft["covered_kg"] == [104.5, 105.5]
    assert ft["fdi_level"] < 1 and ft["stability_margin"] > 1 and ft["seconds"] > 0
    assert main(["keygen", "--out", str(tmp_path / "lab")]) == 0
    out = tmp_path / "cert.json"
    # the default gate asks for the whole payload range: a rig whose gate accepts this sub-range
    rig_file = tmp_path / "lab.toml"
    rig.save(rig_file)
    (tmp_path / "lab.gate.toml").write_text(f'trusted_keys = ["{tmp_path / "lab.pub"}"]\n'
                                            'weaker_than_defaults = true\n[minimum]\nmass_range = [104.5, 105.5]\n')
    assert main(["certify", "--controller", "velocity:-6000", "--mass", "104.5:105.5", "--friction", "absstab",
                 "--rig", str(rig_file), "--key", str(tmp_path / "lab.key"), "--out", str(out)]) == 0
    claims = json.loads(out.read_text())["claims"]
    assert claims["uncertainty"]["friction"].endswith("+zames-falb-covered") and claims["result"]["robustly_stable"]
    certificate.proof._VERIFIED.clear()
    assert certificate.verify_proof(claims, rig)["mu_upper"] < 1

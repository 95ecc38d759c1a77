"""The strut friction's screening model: the added strut damping as a real atom of the LFR and
the locked strut as its own mode, against the linearised rig as independent truth."""
import control as ct
import numpy as np
import pytest

from qcar import uncertainty as U
from qcar.certificate import claims as C
from qcar.plant.linear import actuator_model, jacobian, linearize, loop_delay_model, sensor_model

SMALL = U.UncertaintySpec(m_range=(104.5, 105.5), friction=True)


def _rig_matrices(p, m, d_add):
    """A, B (F_act column), C, D of the linearised rig with strut damping d + d_add."""
    d = float(p.damper.d)
    J = jacobian(p, m, d_C0=d + d_add)
    outs = ("z_C_dot", "z_C_ddot", "phi")
    return J.A, J.B[:, 2:3], np.array([J.C(o) for o in outs]), np.array([J.D(o)[2:3] for o in outs])


@pytest.mark.parametrize("m", [104.5, 105.5])
def test_lfr_with_delta_substituted_is_the_rig_with_added_damping(rig, m):
    """The exact point LFR with delta_f for d_add in {0, ..., D_max} is the rig linearised with
    strut damping d + d_add (the analytic Jacobian, not the LFR's construction)."""
    spec = U.UncertaintySpec(m_range=(104.5, 105.5), friction=True)
    plant = U.point_lfr(rig, spec, m, outputs=("z_C_dot", "z_C_ddot", "phi"))
    fm, lever = plant.friction, U.friction.strut_lever(rig, m)
    assert U.FR in plant.sys.uncertainty
    for d_add in (0.0, 300.0, 12300.0, 0.9 * fm.d_max):
        df = float(fm.delta(d_add, lever))
        assert -1.0 - 1e-12 <= df <= 1.0
        got = plant.sys.evaluate({U.FR: df, U.FRD: np.zeros((1, 1))})
        A, B, Cm, D = _rig_matrices(rig, m, d_add)
        scale = np.abs(A).max()
        assert np.abs(np.asarray(got.A) - A).max() <= 1e-9 * scale, d_add
        assert np.abs(np.asarray(got.B) - B).max() <= 1e-9 * np.abs(B).max()
        assert np.abs(np.asarray(got.C) - Cm).max() <= 1e-9 * scale
        assert np.abs(np.asarray(got.D) - D).max() <= 1e-9 * np.abs(D).max()
        assert fm.value(df, lever=lever) == pytest.approx(d_add, rel=1e-9, abs=1e-6)
    # the map's ends: delta_f = -1 adds nothing, delta_f = 1 adds D_max at the largest lever
    assert fm.value(-1.0) == 0.0 and fm.value(1.0) == pytest.approx(fm.d_max, rel=1e-12)


def test_reduced_lfr_with_friction_at_minus_one_is_the_friction_free_lfr(rig):
    """delta_f = -1 (no added damping) gives the reduced LFR without the screening channel."""
    off = U.plant_lfr(rig, SMALL.replace(friction=False))
    on = U.plant_lfr(rig, SMALL)
    assert on.sizes == {**off.sizes, U.FR: 1, U.FRD: 1} and U.FR not in off.sys.uncertainty
    for d in (-1.0, 0.0, 1.0):
        a, b = on.at(delta=d, df=-1.0), off.at(delta=d)
        for x, y in ((a.A, b.A), (a.B, b.B), (a.C, b.C), (a.D, b.D)):
            assert np.abs(np.asarray(x) - np.asarray(y)).max() <= 1e-9 * max(np.abs(np.asarray(y)).max(), 1.0)


def test_locked_strut_is_the_limit_of_infinite_damping(rig):
    """The locked strut's model (phi held by the strut force) is the limit d_add -> infinity of the
    linearised rig: two of its four eigenvalues converge to the locked ones (the others go to
    -infinity, the fast strut mode, and to 0, the spring creeping through the damper)."""
    m = 105.0
    locked = np.sort_complex(np.linalg.eigvals(U.locked_strut(rig, m)))
    gaps = []
    for d_add in (1e5, 1e6, 1e7):
        e = np.linalg.eigvals(jacobian(rig, m, d_C0=float(rig.damper.d) + d_add).A)
        gaps.append(max(np.abs(e - z).min() for z in locked))
        assert e.real.min() < -d_add * 1e-3          # the fast mode runs away
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] <= 1e-3 * np.abs(locked).max()


def test_locked_mode_follows_the_controller(rig):
    """The stuck strut opens the loop: a stable controller keeps the locked mode stable, a
    controller with an unstable pole does not."""
    from qcar.plant.controllers import DiscreteStateSpace

    spec = SMALL
    assert U.locked_mode(rig, spec, -12500.0).stable
    zero = np.zeros((1, 3))
    unstable = DiscreteStateSpace(A=np.array([[1.01]]), B=zero.copy(), C=np.array([[0.0]]), D=zero.copy(), Ts=1e-3)
    lm = U.locked_mode(rig, spec, unstable)
    assert not lm.stable and lm.controller_radius == pytest.approx(1.01)


def _closed_loop_poles(p, m, R, d_add):
    """Poles of F_act = R z_C_dot on the linearised rig with strut damping d + d_add, the actuator,
    the velocity sensor and the digital loop as a 1.5 Ts delay (python-control, no LFR)."""
    P = linearize(p, m, outputs=("z_C_dot",), d_C0=float(p.damper.d) + d_add)[0, 2]
    G = ct.series(actuator_model(p), ct.ss(P.A, P.B, P.C, P.D))
    meas = ct.series(sensor_model(p, "velocity"), loop_delay_model())
    return ct.feedback(G, R * ct.ss(meas.A, meas.B, meas.C, meas.D), sign=1).poles()


def _unstable_on_grid(p, m, R, d_max):
    """The added dampings of a log grid over (0, d_max] at which the linearised loop is unstable."""
    grid = np.geomspace(10.0, d_max, 60)
    return [d for d in grid if np.max(_closed_loop_poles(p, m, R, d).real) > 1e-6]


def test_screening_verdict_matches_the_rig_with_added_damping(rig):
    """Without actuator-input uncertainty (so the verdict is about the parameters alone): at
    R = -14000 and 104.5-105.5 kg the friction-free mu certifies, the screening refuses, and the
    linearised rig confirms both: stable without added damping, unstable at added dampings inside
    the screening's range from about the analysis's destabilising point on; at R = -10000 the screening
    (with the describing function's error disc) certifies and no added damping of the grid
    destabilises the rig."""
    spec = SMALL.replace(input_unc=0.0)
    off = U.analyse_gain(rig, spec.replace(friction=False), -14000.0)
    on = U.analyse_gain(rig, spec, -14000.0)
    assert off.robustly_stable and not on.robustly_stable and on.mu_lower_peak > 1 and on.locked.stable
    w = on.worst
    assert 0 < w["d_add"] < on.friction_d_max
    assert np.max(_closed_loop_poles(rig, 105.0, -14000.0, 0.0).real) < 0
    bad = _unstable_on_grid(rig, 105.0, -14000.0, on.friction_d_max)
    # the destabilising point: the describing function's error disc (a gain error up to DF_ERROR
    # and a phase error) destabilises no later than the pure damping does, and within its gain error
    assert bad and (1 - U.DF_ERROR) * min(bad) < w["d_add"] <= min(bad)
    ok = U.analyse_gain(rig, spec, -10000.0)
    assert ok.robustly_stable
    # the map's end (a scaling of 1/rho reaches d_add = infinity) bounds mu below
    assert ok.friction_rho <= ok.mu_upper_peak < 1
    assert ok.summary(gain=-10000.0)["friction_mu_floor"] == ok.friction_rho
    assert not _unstable_on_grid(rig, 105.0, -10000.0, ok.friction_d_max)
    assert ok.summary(gain=-10000.0)["friction"] == U.FRICTION_MODEL
    assert off.summary(gain=-14000.0)["friction"] == "none"


def test_claims_name_the_friction_model_and_old_claims_are_friction_free():
    on = SMALL.to_claims()
    assert on["friction"] == U.FRICTION_MODEL
    assert U.UncertaintySpec.from_claims(on) == SMALL
    old = {k: v for k, v in SMALL.replace(friction=False).to_claims().items() if k != "friction"}
    assert U.UncertaintySpec.from_claims(old).friction is False
    assert C._check_uncertainty_schema(old).friction is False
    assert C._check_uncertainty_schema(on).friction is True
    with pytest.raises(C.CertificateError, match="claims.uncertainty.friction"):
        C._check_uncertainty_schema({**on, "friction": "lugre"})
    with pytest.raises(U.UncertaintyError, match="friction"):
        SMALL.replace(friction="on").validate()


def test_cli_friction_option(rig, capsys, tmp_path):
    """qcar mu: the screening by default, --friction off the friction-free analysis, each the
    library's analysis of the same spec; a rig without friction needs --friction off."""
    import json

    from qcar.cli.main import main

    args = ["mu", "--gain", "-12500", "--mass", "104.5:105.5", "--freqs", "20", "--json"]
    for extra, friction in (([], True), (["--friction", "off"], False)):
        assert main([*args, *extra]) == 0
        [got] = json.loads(capsys.readouterr().out)
        # (--json optimises the upper bound fully at every frequency, as its curve shows)
        want = U.analyse_gain(rig, SMALL.replace(friction=friction), -12500.0, 20, screen_maxiter=None)
        assert got["mu_upper_peak"] == want.mu_upper_peak
        assert got["friction"] == (U.FRICTION_MODEL if friction else "none")
        assert ("locked_strut" in got) is friction
    with pytest.raises(SystemExit) as e:
        main(["mu", "--gain", "-5000", "--friction", "sometimes"])
    assert e.value.code == 2 and "--friction" in capsys.readouterr().err
    bare = tmp_path / "bare.toml"
    rig.replace(**{"friction.model": "none"}).save(bare)
    assert main(["mu", "--gain", "-5000", "--rig", str(bare)]) == 2
    assert "--friction off" in capsys.readouterr().err


def test_sampled_data_range_keeps_the_zoh_model_true(rig):
    """On the sampled-data loop the screening's range is capped where the ZOH model of the LFR
    (channels held) still has the exact ZOH loop's poles: at delta_f = 1 both have the same
    spectral radius, while with the continuous loop's (stick-window) range the held model is far off."""
    from qcar.plant.controllers import VelocityFeedback

    ctrl = VelocityFeedback(-8000.0)
    capped = U.controller_plant(rig, SMALL, ctrl, Ts=1e-3)
    # the continuous loop's map has the same cap (the rig's 1 ms); a tiny Ts leaves the stick window's
    assert U.plant_lfr(rig, SMALL).friction.d_max == pytest.approx(capped.friction.d_max, rel=1e-12)
    assert capped.friction.d_max < U.plant_lfr(rig, SMALL, Ts=1e-6).friction.d_max

    def radii(plant, df):
        cl = U.discrete_closed_loop(rig, plant, SMALL, ctrl)
        vals = {U.TP: 0.0, U.FR: df, U.DACT: np.zeros((1, 1)), U.FRD: np.zeros((1, 1))}
        held = cl.evaluate({k: v for k, v in vals.items() if k in cl.uncertainty})
        exact = U.exact_discrete_loop(rig, plant, SMALL, ctrl, {U.TP: 0.0, U.FR: df})
        return (np.abs(np.linalg.eigvals(np.asarray(held.A))).max(), np.abs(np.linalg.eigvals(exact)).max())

    for df in (-1.0, 0.0, 1.0):
        held, exact = radii(capped, df)
        assert exact < 1 and abs(held - exact) <= 1e-5
    uncapped = U.plant_lfr(rig, SMALL, Ts=1e-6, outputs=("z_C_dot",), inputs=("F_act",))
    held, exact = radii(uncapped, 1.0)
    assert exact < 1 < held

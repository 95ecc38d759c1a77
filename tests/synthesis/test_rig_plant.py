"""The rig side of qcar.synthesis: the generalised plant against the exact linearisation, the
committed synthesised controller (rig/controllers/mu_synth.toml) on the exact sampled-data
loop, and qcar synth's input checks."""
import hashlib
import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
import tomllib

import qcar
from qcar import uncertainty as U
from qcar.cli import main
from qcar.plant.linear import actuator_model, jacobian, linearize, loop_delay_model, sensor_model
from qcar.synthesis import load_weights
from qcar.synthesis.rig import SENSOR_OF, rig_plant, washout_filter

ROOT = Path(__file__).resolve().parents[2]
CTRL = ROOT / "rig" / "controllers" / "mu_synth.toml"
SPEC = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.4, eta_d=0.4, input_unc=0.2)
MEAS = ("z_C_ddot", "z_C_dot")   # the default measurements (rig.py: phi is optional)


@pytest.fixture(scope="module")
def rig():
    return rig_plant(qcar.Params.testrig(), SPEC, load_weights())


def test_generalised_plant_matches_the_exact_linearisation(rig):
    """u -> e and u -> y at 45 / 85 / 125 kg (delta_TP from eq. 18, strut and actuator
    uncertainty at 0) against the weights times G_lin(m) * G_act, and delay * wash-out *
    sensor * G_lin(m) * G_act, built directly from qcar.linearize (no LFR): equal to the
    LFR's fit error.  Travel and tyre load come from the LFR too, so they vary with the mass."""
    p = qcar.Params.testrig()
    W = load_weights()
    ol = rig.open_loop
    nd = len(rig.disturbances)
    wo = washout_filter(W.washout, 1)
    w = np.geomspace(0.5, 300, 25)
    for m in (45.0, 85.0, 125.0):
        vals = {"delta_TP": float(U.delta_tp(SPEC, m)), "delta_c": 0.0, "delta_d": 0.0, "Delta_act": np.zeros((1, 1))}
        G = ol.evaluate(vals)
        lin = linearize(p, m, outputs=MEAS + ("deflection", "tyre_load"))[:, 2] * actuator_model(p)
        for k, sig in enumerate(MEAS):
            ref = loop_delay_model() * wo * sensor_model(p, SENSOR_OF[sig]) * lin[k, 0]
            got, want = G[4 + k, nd](1j * w), ref(1j * w)
            assert np.max(np.abs(got - want) / np.abs(want)) < 0.02, (m, sig)
        for row, (name, k) in enumerate((("acceleration", 0), ("travel", 2), ("tyre_load", 3))):
            ref = W.errors[name].tf() * lin[k, 0]
            got, want = G[row, nd](1j * w), ref(1j * w)
            assert np.max(np.abs(got - want)) < 0.03 * np.max(np.abs(want)), (m, name)
        # the force error is the weighted command itself
        assert np.allclose(G[3, nd](1j * w), W.errors["force"].tf()(1j * w))


def test_generalised_plant_structure(rig):
    nw = sum(r for r, _ in rig.blocks[:-1])
    assert rig.P.ninputs == nw + len(rig.disturbances) + 1
    assert rig.P.noutputs == nw + 4 + len(MEAS)
    assert rig.blocks[-1] == (len(rig.disturbances), 4)
    assert rig.disturbances == ["road", "noise_z_C_ddot", "noise_z_C_dot"] and rig.y_trim == [0.0, 0.0]
    with_phi = rig_plant(qcar.Params.testrig(), SPEC, load_weights(), ("z_C_ddot", "phi", "z_C_dot"))
    assert with_phi.disturbances[-1] == "phi_offset"
    assert with_phi.y_trim[1] == pytest.approx(qcar.trim(qcar.Params.testrig(), 85.0).phi0)


def _ctrl():
    return tomllib.loads(CTRL.read_text())


def test_committed_controller_carries_its_design_point_and_provenance():
    data = _ctrl()
    c, prov = data["controller"], data["provenance"]
    assert c["type"] == "statespace" and c["Ts"] == 0.001 and c["inputs"] == list(MEAS)
    assert c["y_trim"] == [0.0, 0.0]   # z_C_ddot and z_C_dot are 0 at the trim of every mass
    # the file was synthesised with the weights now in the repository
    assert prov["weights_sha256"] == hashlib.sha256((ROOT / "rig" / "weights.toml").read_bytes()).hexdigest()
    assert prov["mass_range"] == [45.0, 125.0] and prov["param_unc"] == 0.4 and prov["input_unc"] == 0.2
    n = np.asarray(c["A"]).shape[0]
    assert n == prov["order"] and np.asarray(c["B"]).shape == (n, len(MEAS))
    assert prov["mu_rs_upper"] < 1 and prov["mu_rp_upper"] < 1


def _h2(sys) -> float:
    """The discrete H2 norm: the RMS response to unit white noise per sample."""
    from scipy import linalg

    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    P = linalg.solve_discrete_lyapunov(A, B @ B.T)
    return float(np.sqrt((C @ P @ C.T + D @ D.T)[0, 0]))


def test_committed_controller_has_zero_dc_gain_and_no_static_force_off_design():
    """The wash-out in the controller (rig.py): K(z = 1) = 0 from every input, so neither a
    trim offset nor a sensor bias gives a static force and the velocity is not integrated;
    on the nonlinear rig at 45 and 125 kg (the design point is 85 kg) on a flat road the mean
    command after 2 s is below 0.5 N (the first session's controller held 358 N at 45 kg).
    What remains is the sensors' noise through the controller: the command's spread equals the
    H2 prediction (noise and quantisation of each sensor, white per sample) within 5 %. The
    controller needs phase lead against the 20 ms actuator to meet the 45 kg criterion, so that
    spread is ~8 N on the command (docs/synthesis.md section 7); the actuator's lag filters it to
    below 3 N of applied force."""
    c = _ctrl()["controller"]
    A, B, C, D = (np.asarray(c[k], float) for k in "ABCD")
    dc = C @ np.linalg.solve(np.eye(A.shape[0]) - A, B) + D
    assert np.max(np.abs(dc)) < 1e-6 * np.max(np.abs(D))
    assert np.max(np.abs(np.linalg.eigvals(A))) < 1.0
    p = qcar.Params.testrig()
    K = ct.ss(A, B, C, D, c["Ts"])
    sens = [getattr(p.sensors, SENSOR_OF[s]) for s in MEAS]
    noise = math.hypot(*(_h2(K[0, i]) * math.hypot(s.noise_std, s.quantum / math.sqrt(12)) for i, s in enumerate(sens)))
    for m in (45.0, 125.0):
        r = qcar.simulate(p, m, qcar.roads.Road.flat(5.0), str(CTRL), t_end=5.0)
        late = r.t >= 2.0
        F = r.signals["F_cmd"][late]
        assert abs(np.mean(F)) < 0.5, m
        assert np.std(F) == pytest.approx(noise, rel=0.05), m
        assert np.std(r.signals["F_act"][late]) < 3.0, m


def test_committed_controller_is_stable_on_the_exact_sampled_data_loop_at_the_corners():
    """Independent of mu: the exact ZOH equivalent of the continuous loop (exact linearisation
    at the mass, strut rates at +-40 %, actuator, sensors), one sample of compute delay and the
    discrete controller file: all poles inside the unit circle at 45 / 85 / 125 kg x 9 corners."""
    p = qcar.Params.testrig()
    c = _ctrl()["controller"]
    Kd = ct.ss(np.asarray(c["A"]), np.asarray(c["B"]), np.asarray(c["C"]), np.asarray(c["D"]), c["Ts"])
    sens = ct.append(*[sensor_model(p, SENSOR_OF[s]) for s in MEAS])
    delay = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], c["Ts"])
    worst = 0.0
    for m in (45.0, 85.0, 125.0):
        J = jacobian(p, m)
        for fc in (0.6, 1.0, 1.4):
            for fd in (0.6, 1.0, 1.4):
                G = sens * linearize(p, m, outputs=MEAS, c_C0=fc * p.spring.c, d_C0=fd * J.d_C0)[:, 2] * actuator_model(p)
                loop = ct.feedback(ct.c2d(G, c["Ts"], "zoh") * delay, Kd, sign=+1)
                worst = max(worst, np.max(np.abs(np.linalg.eigvals(loop.A))))
    assert worst < 1.0


@pytest.mark.parametrize("argv, msg", [
    (["--mass", "30:125"], "outside the rig's payload range"),
    (["--param-unc", "1.5"], "--param-unc 1.5"),
    (["--measure", "z_C_ddot,speed"], "--measure"),
    (["--order", "0"], "--order 0"),
    (["--iterations", "0"], "--iterations 0"),
    (["--weights", "/nonexistent/w.toml"], "no such weights file"),
])
def test_synth_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, msg):
    out = tmp_path / "k.toml"
    assert main(["synth", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_synth_out_must_be_toml_in_an_existing_directory(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "nodir" / "k.toml")]) == 2
    assert main(["synth", "--out", str(tmp_path / "k.json")]) == 2
    assert not list(tmp_path.iterdir())


@pytest.mark.slow   # a real qcar synth run costs 2-3 min
def test_synth_hinf_run_writes_a_loadable_controller_and_the_json_keys(tmp_path, capsys):
    """A short real run (one H-infinity step, fixed order, a coarse sampled-data check). --order sets
    K's order; the exported controller has the measurements' wash-out (rig.py) on top: 8 + 2."""
    out = tmp_path / "k.toml"
    assert main(["synth", "--method", "hinf", "--order", "8", "--freqs", "24", "--out", str(out), "--json"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert set(o) == {"method", "mu_rp_peak", "mu_rs_peak", "iterations", "order", "Ts", "out", "skew", "friction",
                      "locked_strut"}
    assert o["friction"] == "strut-damping-df-disc" and o["locked_strut"]["stable"] is True   # the default
    assert o["method"] == "hinf" and o["skew"] is False and o["order"] == 10 and o["Ts"] == 0.001 and o["out"] == str(out)
    assert len(o["iterations"]) == 1 and set(o["iterations"][0]) == {"gamma", "mu_upper"}
    assert 0 < o["mu_rs_peak"] < 1  # the nominal H-infinity design is already robustly stable, friction on too
    data = tomllib.loads(out.read_text())
    assert np.asarray(data["controller"]["A"]).shape == (10, 10)   # K' of order 8 times the 2-state wash-out
    assert data["provenance"]["mu_rs_upper"] == pytest.approx(o["mu_rs_peak"])
    assert math.isfinite(o["mu_rp_peak"])


@pytest.fixture(scope="module")
def rig_check_result():
    from qcar.compare import rig_check

    return rig_check(qcar.Params.testrig(), str(CTRL))


def test_committed_controller_passes_every_rig_check_criterion(rig_check_result):
    """Issue 10's nonlinear check (compare.rig_check: C++ rig with eq. 8 friction, 10 s of ISO
    8608 C at 10 m/s, seeds 1-3, 45/85/125 kg; +-40 % strut corners): every criterion passes,
    at every mass -- RMS acceleration at least 20 % below passive (45 kg included) and below
    velocity:-3000, travel and dynamic tyre load at most 1.1 x passive, the command inside the
    force limit, every run stable (settled or decaying on the quiet road)."""
    chk = rig_check_result
    assert chk.passed, "\n".join(chk.lines())
    for m in (45.0, 85.0, 125.0):
        assert all(ok for ok, _, _ in chk.per_mass[m].values()), (m, chk.per_mass[m])
    assert chk.per_mass[45.0]["acc/passive"][1] <= 0.8


def _old_shape_weights():
    """The committed weights with the previous sessions' frequency shapes: acceleration relaxed
    above 10 Hz (0.5 -> 0.25 at 10 Hz -> 0.02) and force expensive above 8 Hz (0.0004 -> 0.002
    at 8 Hz -> 0.05), every level as now."""
    import dataclasses

    from qcar.synthesis.weights import Weight

    W = load_weights()
    errors = dict(W.errors, acceleration=Weight(0.5, 0.02, 10.0, 0.25, 1), force=Weight(0.0004, 0.05, 8.0, 0.002, 1))
    return dataclasses.replace(W, errors=errors)


def test_the_old_weight_shapes_not_the_friction_missed_45_kg():
    """docs/synthesis.md section 7: the same nominal H-infinity K step with the old frequency shapes
    (acceleration relaxed above 10 Hz, force expensive above 8 Hz) misses the 20 % at 45 kg on
    the rig with eq. 8 friction, while the committed flat weights meet it (test above): the
    shapes told the design to ignore the band above 8 Hz where most of the 45 kg acceleration lies."""
    from qcar.compare import compare
    from qcar.plant.controllers import DiscreteStateSpace
    from qcar.synthesis.design import synthesise

    p = qcar.Params.testrig()
    r = synthesise(p, SPEC, _old_shape_weights(), method="hinf", check=False)
    Kd = r.Kd
    old = DiscreteStateSpace(A=np.asarray(Kd.A), B=np.asarray(Kd.B), C=np.asarray(Kd.C), D=np.asarray(Kd.D),
                             Ts=0.001, inputs=MEAS, source="old-shape-weights")
    c = compare(p, ["passive", old, str(CTRL)], [45.0], ["iso8608:C"], (1, 2, 3), keep_signals=False)
    ratio = {name: c.row(name, 45.0, "iso8608:C")["rms_acc_vs_passive"] for name in c.controllers[1:]}
    assert ratio["old-shape-weights"] > 0.9 and ratio[str(CTRL)] <= 0.8, ratio


def test_the_strut_friction_still_costs_most_of_the_45_kg_acceleration():
    """With the strut friction switched off (same roads, seeds; against the frictionless passive
    rig) the same controller reaches far lower RMS acceleration at 45 kg than with eq. 8 friction:
    the friction remains the largest single term there, the flat weights only stopped the design
    from giving the band it acts in away."""
    from qcar.compare import compare

    ratios = []
    for model in ("none", "stribeck"):
        p = qcar.Params.testrig().replace(**{"friction.model": model})
        c = compare(p, ["passive", str(CTRL)], [45.0], ["iso8608:C"], (1, 2, 3), keep_signals=False)
        r = c.row(c.controllers[1], 45.0, "iso8608:C")
        assert r["rms_travel_vs_passive"] <= 1.1 and r["rms_tyre_vs_passive"] <= 1.1
        ratios.append(r["rms_acc_vs_passive"])
    assert ratios[0] < 0.65 < 0.7 < ratios[1] <= 0.8, ratios

"""qcar.linearize: the analytic Jacobian against central differences of the C++ right-hand side,
and the actuator/sensor/loop LTI models against their defining formulas."""
import math

import numpy as np
import pytest

import qcar
from qcar import _plant
from qcar.plant.linear import OUTPUTS, actuator_model, jacobian, linearize, loop_delay_model, sensor_model
from qcar.plant.params import ParamsError

MASSES = [45.0, 63.5, 85.0, 104.25, 125.0]


def _fd_jacobian(p, m, h=(1e-7, 1e-6, 1e-7, 1e-5, 1e-7, 1e-6, 1e-2)):
    """Central differences of the C++ rhs over [z_C, z_C_dot, phi, phi_dot, z_R, z_R_dot, F_act]
    at the trim (F_act is the actuator state x[4]: the force the strut sees)."""
    model = _plant.Model(p.to_core(), m)
    x0 = np.asarray(model.trim_state(), float)
    J = np.zeros((4, 7))
    for k in range(7):
        def f(sign):
            x, zr, zrd = x0.copy(), 0.0, 0.0
            if k < 4:
                x[k] += sign * h[k]
            elif k == 4:
                zr = sign * h[k]
            elif k == 5:
                zrd = sign * h[k]
            else:
                x[4] += sign * h[k]
            return np.asarray(model.rhs(x, z_R=zr, z_R_dot=zrd, u_act=0.0), float)[:4]
        J[:, k] = (f(1) - f(-1)) / (2 * h[k])
    return J


@pytest.mark.parametrize("m", MASSES)
def test_jacobian_equals_central_differences(m):
    p = qcar.Params.testrig().replace(**{"friction.model": "none"})
    J = jacobian(p, m)
    Jfd = _fd_jacobian(p, m)
    Ja = np.hstack([J.A, J.B])
    scale = np.abs(Jfd).max(axis=1, keepdims=True)
    assert np.all(np.abs(Ja - Jfd) <= 1e-7 * scale + 1e-9), (Ja, Jfd)


def test_linearised_friction_is_the_viscous_slope():
    # Coulomb level 0: in slip the friction force is -d_visc v exactly, so the right-hand side is
    # smooth at the trim and its derivative includes d_visc (what linearize(friction=True) adds).
    p = qcar.Params.testrig().replace(**{"friction.model": "coulomb_viscous", "friction.F_coul": 0.0,
                                         "friction.d_visc": 300.0})
    J = jacobian(p, 70.0)
    assert J.d_C0 == pytest.approx(p.damper.d + 300.0)
    Jfd = _fd_jacobian(p, 70.0)
    assert np.allclose(np.hstack([J.A, J.B]), Jfd, rtol=1e-6, atol=1e-7)
    J0 = jacobian(p, 70.0, friction=False)
    assert not np.allclose(J0.A, Jfd[:, :4], rtol=1e-3)  # the friction term is really there


def test_affine_in_strut_rates():
    p = qcar.Params.testrig().replace(**{"friction.model": "none"})
    base = jacobian(p, 85.0)
    for c, d in ((20000.0, 700.0), (45000.0, 1400.0)):
        other = linearize(p, 85.0, c_C0=c, d_C0=d)
        pc = p.replace(**{"spring.c": c, "damper.d": d})
        # same trim angle needs the free length adjusted so that only the rates change
        tr = qcar.trim(p, 85.0)
        pc = pc.replace(**{"spring.free_length": tr.l_S0 + tr.F_S0 / c})
        assert np.allclose(other.A, _fd_jacobian(pc, 85.0)[:, :4], rtol=1e-6, atol=1e-6)
        assert np.allclose(other.A, base.A0 + c * base.Ac + d * base.Ad)


def test_outputs_by_name_and_eq14_default():
    p = qcar.Params.testrig()
    G = linearize(p, 45.0)
    assert G.output_labels == ["z_C_ddot", "phi"] and G.input_labels == ["z_R", "z_R_dot", "F_act"]
    assert G.state_labels == ["z_C", "z_C_dot", "phi", "phi_dot"]
    assert np.allclose(G.C[0], G.A[1]) and np.allclose(G.D[0], G.B[1])  # eq. (14)
    H = linearize(p, 45.0, outputs=list(OUTPUTS))
    tr = qcar.trim(p, 45.0)
    lS1 = -p.geometry.l_A * p.geometry.l_T * math.sin(tr.phi0) / tr.l_S0
    assert H.C[4, 2] == pytest.approx(-lS1)                      # deflection = -l_S' phi
    assert H.C[5, 0] == pytest.approx(-p.tyre.c_W)               # dynamic tyre load
    assert H.D[5, 0] == pytest.approx(p.tyre.c_W)
    # the strut's extension rate is minus the deflection's derivative: -C_deflection (A x + B u)
    assert np.allclose(H.C[6], -H.C[4] @ H.A, rtol=1e-12) and np.allclose(H.D[6], -H.C[4] @ H.B, atol=1e-15)
    assert H.C[6, 3] == pytest.approx(lS1)
    with pytest.raises(ParamsError, match="allowed names"):
        linearize(p, 45.0, outputs=["bogus"])


def test_passive_poles_are_a_stable_two_mass_system():
    p = qcar.Params.testrig()
    for m in MASSES:
        lam = np.linalg.eigvals(linearize(p, m).A)
        assert np.all(lam.real < 0)
        assert np.sum(np.abs(lam.imag) > 0) == 4  # body and wheel-hop modes are oscillatory


def test_actuator_and_sensor_models():
    p = qcar.Params.testrig()
    for order in (1, 3):
        G = actuator_model(p, order)
        a = p.actuator
        w = np.array([1.0, 30.0, 200.0])
        lag = 1 / (a.T ** 2 * (1j * w) ** 2 + 2 * a.d * a.T * 1j * w + 1)
        resp = np.array([complex(G(1j * wk)) for wk in w])
        assert np.allclose(np.abs(resp), np.abs(lag), rtol=1e-9)        # Pade is all-pass
        phase = np.angle(resp / lag)
        if order == 1:  # (1 - s tau/2)/(1 + s tau/2): phase -2 atan(w tau/2) exactly
            assert np.allclose(phase, -2 * np.arctan(w * a.tau / 2), atol=1e-9)
        else:           # third order: the delay's phase -w tau to 1e-4 rad up to w tau = 0.4
            assert np.allclose(phase, -w * a.tau, atol=1e-4)
    S = sensor_model(p, "velocity", 2)
    s = p.sensors.velocity
    assert S.input_labels == ["z_C_dot"] and S.output_labels == ["z_C_dot_meas"]
    assert abs(complex(S(1j * 10))) == pytest.approx(abs(1 / (s.T ** 2 * (10j) ** 2 + 2 * s.d * s.T * 10j + 1)))
    L = loop_delay_model(1e-3, 1)
    assert np.angle(complex(L(1j * 50))) == pytest.approx(-50 * 1.5e-3, rel=1e-3)
    with pytest.raises(ParamsError, match="pade order"):
        actuator_model(p, -1)

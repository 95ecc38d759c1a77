"""The friction screening's verdicts against the nonlinear rig: the gains the friction-free model
certifies but the rig turns into a limit cycle are refused by default (and still certified with
--friction off, with the friction-free numbers), and at the screening's certified boundary of a
payload sub-range the nonlinear rig with friction settles after bumps and a rough road at both
ends of the sub-range, while a gain 3 % beyond the boundary is refused."""
import json

import pytest

import qcar
from qcar import uncertainty as U
from qcar.cli.main import main
from qcar.plant.controllers import VelocityFeedback
from qcar.plant.simulation import STABLE_VERDICTS

# The friction-free model's verdicts on the two heavy-payload gains (velocity feedback, the default
# uncertainty, the reduced LFR): the numbers --friction off must keep.
FRICTION_FREE = {(-12500.0, "104.5:105.5"): 0.9307, (-14000.0, "124:125"): 0.8149}

# The screening's certified boundary per sub-range [N s/m] (qcar mu's bisection to 25 N s/m with the
# default uncertainty and frequency grid; docs/uncertain-model.md, section 2.1).
BOUNDARY = {(45.0, 65.0): -5779.0, (85.0, 105.0): -9375.0, (105.0, 125.0): -10139.0}

ROADS = {"1 cm bump": qcar.roads.bump(0.01, 0.5, 10.0, duration=1.0),
         "5 cm bump": qcar.roads.bump(0.05, 0.5, 10.0, duration=1.0),
         "ISO C": qcar.roads.iso8608("C", 10.0, 5.0, seed=1)}


def _mu_json(capsys, *args):
    assert main(["mu", *args, "--json"]) == 0
    [out] = json.loads(capsys.readouterr().out)
    return out


@pytest.mark.parametrize("gain,mass", list(FRICTION_FREE))
def test_heavy_payload_gains_are_refused_by_default_and_friction_off_is_unchanged(capsys, gain, mass):
    on = _mu_json(capsys, "--gain", f"{gain:g}", "--mass", mass)
    assert on["friction"] == U.FRICTION_MODEL and not on["robustly_stable"] and on["mu_lower_peak"] > 1
    off = _mu_json(capsys, "--gain", f"{gain:g}", "--mass", mass, "--friction", "off")
    assert off["friction"] == "none" and off["robustly_stable"]
    assert off["mu_upper_peak"] == pytest.approx(FRICTION_FREE[(gain, mass)], rel=1e-3)


@pytest.mark.parametrize("gain,mass", list(FRICTION_FREE))
def test_certify_will_not_sign_a_proof_of_them(tmp_path, capsys, gain, mass):
    """On a rig whose gate asks for this narrow payload range only, qcar certify writes the refusal
    as evidence only: not robustly stable, no proof, and the rig's gate refuses it; --friction off
    that gate refuses to sign (it requires the screening, the default); where the gate file also
    takes friction-free proofs, the friction-free proof is signed and that gate accepts it."""
    from qcar import certificate

    rig = qcar.Params.testrig()
    rig_file = tmp_path / "lab.toml"
    rig.save(rig_file)
    lo, hi = mass.split(":")
    (tmp_path / "lab.gate.toml").write_text(f"weaker_than_defaults = true\n[minimum]\nmass_range = [{lo}, {hi}]\n")
    policy = certificate.Policy.for_rig(rig, str(rig_file))
    assert main(["keygen", "--out", str(tmp_path / "lab")]) == 0
    out = tmp_path / "cert.json"
    base = ["certify", "--controller", f"velocity:{gain:g}", "--mass", mass, "--key", str(tmp_path / "lab.key"),
            "--out", str(out), "--rig", str(rig_file)]
    assert main(base) == 0
    printed = capsys.readouterr().out
    claims = json.loads(out.read_text())["claims"]
    assert claims["uncertainty"]["friction"] == U.FRICTION_MODEL
    assert not claims["result"]["robustly_stable"] and claims["proof"] is None
    assert certificate.refusals(claims, policy)
    assert "will NOT accept" in printed
    out.unlink()
    assert main([*base, "--friction", "off"]) == 2
    assert "friction model 'none'" in capsys.readouterr().err and not out.exists()
    (tmp_path / "lab.gate.toml").write_text(f"weaker_than_defaults = true\n[minimum]\nmass_range = [{lo}, {hi}]\n"
                                            'friction = "none"\n')
    assert main([*base, "--friction", "off"]) == 0
    off = json.loads(out.read_text())["claims"]
    assert off["uncertainty"]["friction"] == "none" and off["result"]["robustly_stable"]
    assert certificate.refusals(off, policy)                 # (the first gate's)
    assert not certificate.refusals(off, certificate.Policy.for_rig(rig, str(rig_file)))


@pytest.mark.parametrize("m_range", list(BOUNDARY), ids=lambda r: f"{r[0]:g}-{r[1]:g}kg")
def test_the_certified_boundary_holds_on_the_nonlinear_rig(rig, m_range):
    R = BOUNDARY[m_range]
    spec = U.UncertaintySpec(m_range=m_range, friction=True)
    plant = U.plant_lfr(rig, spec)
    at = U.analyse_gain(rig, spec, R, plant=plant, prescreen=True)
    beyond = U.analyse_gain(rig, spec, 1.03 * R, plant=plant, prescreen=True)
    assert at.robustly_stable and at.result.guarantee == "whole frequency axis"
    assert not beyond.robustly_stable
    for m in m_range:
        for name, road in ROADS.items():
            res = qcar.simulate(rig, m, road=road, controller=VelocityFeedback(R), t_end=road.duration)
            assert res.verdict in STABLE_VERDICTS, (m, name, res.verdict_text())

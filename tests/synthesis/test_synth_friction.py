"""qcar synth --friction: the design covers the strut friction's screening model (an added strut
damping as a real parameter, the locked strut checked on the result), the file's [provenance]
says so, and qcar mu / qcar certify analyse what the design covered."""
import argparse
import json

import numpy as np
import pytest
import tomllib

from qcar.cli import main
from qcar.cli.main import UsageError

MASS = "80:90"   # the smallest affordable case: a narrow payload range, one K step, few frequencies


@pytest.fixture(scope="module")
def synthesised(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthfric") / "ctrl.toml"
    code = main(["synth", "--mass", MASS, "--method", "dk", "--iterations", "1", "--freqs", "20",
                 "--friction", "on", "--out", str(out), "--json"])
    assert code == 0
    return out


def test_a_friction_on_design_is_certified_by_qcar_mu_with_friction_on(synthesised, capsys):
    capsys.readouterr()
    prov = tomllib.loads(synthesised.read_text())["provenance"]
    # the design's own sampled-data check already covers the screening: mu >= rho of the map
    assert 0.9 < prov["mu_rs_upper"] < 1
    assert main(["mu", "--controller", str(synthesised), "--mass", MASS, "--param-unc", "0.4", "--input-unc", "0.2",
                 "--freqs", "40", "--json"]) == 0
    [o] = json.loads(capsys.readouterr().out)
    assert o["friction"] == "strut-damping-df-disc"
    assert o["robustly_stable"] is True and o["mu_upper_peak"] < 1
    assert o["locked_strut"]["stable"] is True
    # qcar mu's independent analysis (its own LFR of the controller's inputs) agrees with the design's check
    assert o["mu_upper_peak"] == pytest.approx(prov["mu_rs_upper"], rel=0.02)


def test_the_provenance_records_the_friction_model_and_the_locked_strut_of_the_result(synthesised):
    data = tomllib.loads(synthesised.read_text())
    prov, ctrl = data["provenance"], data["controller"]
    assert prov["friction"] == "strut-damping-df-disc"
    # the locked-strut mode: the controller runs open loop while the strut sticks, so its own poles
    # decide; recomputed here from the file's A
    radius = float(np.max(np.abs(np.linalg.eigvals(np.array(ctrl["A"])))))
    assert prov["controller_spectral_radius"] == pytest.approx(radius, rel=1e-12)
    assert prov["locked_strut_stable"] is (radius < 1)


def _certify_args(ctrl, *extra):
    from qcar.cli import certify

    parser = argparse.ArgumentParser()
    certify.add_arguments(parser)
    return parser.parse_args(["--controller", str(ctrl), "--key", "k", "--out", "c.json", *extra])


def test_certify_takes_the_friction_model_from_the_provenance(synthesised, tmp_path):
    from qcar.cli import certify

    args = _certify_args(synthesised)
    taken = certify._fill_from_provenance(args, certify._controller(str(synthesised)))
    assert args.friction == "on" and "friction" in taken
    off = tmp_path / "off.toml"
    off.write_text(synthesised.read_text().replace('friction = "strut-damping-df-disc"', 'friction = "none"'))
    args = _certify_args(off)
    certify._fill_from_provenance(args, certify._controller(str(off)))
    assert args.friction == "off"
    args = _certify_args(off, "--friction", "on")        # an option given beats the provenance
    assert "friction" not in certify._fill_from_provenance(args, certify._controller(str(off)))
    assert args.friction == "on"
    bad = tmp_path / "bad.toml"
    bad.write_text(synthesised.read_text().replace('friction = "strut-damping-df-disc"', 'friction = "coulomb"'))
    with pytest.raises(UsageError, match=r"\[provenance\] friction = 'coulomb'.*allowed 'none'"):
        certify._fill_from_provenance(_certify_args(bad), certify._controller(str(bad)))


def test_qcar_mu_rp_analyses_the_model_of_the_provenance(synthesised):
    from qcar.synthesis.design import design_friction

    prov = tomllib.loads(synthesised.read_text())["provenance"]
    assert design_friction(prov, synthesised) is True
    assert design_friction({k: v for k, v in prov.items() if k != "friction"}, synthesised) is False
    with pytest.raises(ValueError, match="provenance friction = 'x'"):
        design_friction({**prov, "friction": "x"}, synthesised)


def test_friction_off_reproduces_the_friction_free_synthesis():
    """--friction off is the seed paper's model: the nominal H-infinity design (the committed file's
    best iterate, section 5 of docs/synthesis.md) comes out as the committed controller."""
    import control as ct

    import qcar
    from qcar import uncertainty as U
    from qcar.synthesis import load_weights
    from qcar.synthesis.design import synthesise
    from qcar.synthesis.rig import rig_plant

    p = qcar.Params.testrig()
    spec = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.4, eta_d=0.4, input_unc=0.2)
    assert rig_plant(p, spec, load_weights(None)).friction is None
    r = synthesise(p, spec, load_weights(None), method="hinf", check=False)
    assert r.locked is None
    from pathlib import Path

    c = tomllib.loads((Path(__file__).resolve().parents[2] / "rig" / "controllers" / "mu_synth.toml").read_text())
    c = c["controller"]
    committed = ct.ss(*(np.array(c[k]) for k in "ABCD"), c["Ts"])
    z = np.exp(1j * np.geomspace(0.1, 3000, 200) * c["Ts"])
    a, b = (np.array([np.asarray(K(zk)) for zk in z]) for K in (r.Kd, committed))
    assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b))


def test_the_synth_plot_marks_the_nyquist_frequency(tmp_path, monkeypatch):
    import math

    from qcar.io import report
    from qcar.synthesis.export import DiscreteMu
    from qcar.synthesis.plots import plot_check

    figs = []
    monkeypatch.setattr(report, "save_figure", lambda fig, path, option, dpi: figs.append(fig))
    w = np.geomspace(1, 3138, 30)
    curve = (w, 0.5 + 0 * w, 0.5 + 0 * w)
    plot_check(DiscreteMu(0.5, 0.5, 0.9, 0.9, w, curve, curve), tmp_path / "s.png", nyquist=math.pi / 1e-3)
    [line] = [ln for ln in figs[0].axes[0].get_lines() if "Nyquist" in ln.get_label()]
    assert np.allclose(line.get_xdata(), math.pi / 1e-3)

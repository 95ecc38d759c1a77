"""The μ gate: qcar certify writes a certificate; qcar hil enables the drive only with one that
covers the rig, the controller and the mass, with μ < 1."""
import json

import pytest

import qcar
from qcar import certificate
from qcar.cli import main


@pytest.fixture(scope="module")
def cert_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cert") / "cert.json"
    code = main(["certify", "--controller", "velocity:-3000", "--mass", "45:125", "--freqs", "30",
                 "--out", str(path)])
    assert code == 0
    return path


def hil(tmp_path, *extra):
    log = tmp_path / "log"
    code = main(["hil", "--controller", extra[0], "--mass", extra[1], "--duration", "0.2", "--log-dir", str(log),
                 "--quiet", *extra[2:]])
    return code, log


def test_certificate_content(cert_path, rig):
    cert = json.loads(cert_path.read_text())
    assert cert["format"] == certificate.FORMAT
    assert cert["controller"] == "velocity:-3000"
    assert cert["mass_range"] == [45.0, 125.0]
    assert cert["robustly_stable"] is True and cert["mu_upper_peak"] < 1
    assert cert["rig"]["params_sha256"] == certificate.rig_digest(rig)


def test_certified_run_goes_on_the_loop(cert_path, tmp_path):
    code, log = hil(tmp_path, "velocity:-3000", "60", "--certificate", str(cert_path))
    assert code == 0
    gate = json.loads((log / "summary.json").read_text())["gate"]
    assert gate["checked"] and not gate["no_gate"] and "certified" in gate["note"]


@pytest.mark.parametrize("controller, mass, message", [
    ("velocity:-5000", "60", "certifies controller 'velocity:-3000', not 'velocity:-5000'"),
    ("velocity:-3000", "130", "certifies m_C in [45, 125] kg; --mass 130 kg is outside"),
])
def test_gate_refuses_what_the_certificate_does_not_cover(cert_path, tmp_path, capsys, controller, mass, message):
    code, log = hil(tmp_path, controller, mass, "--certificate", str(cert_path))
    assert code == 2
    assert message in capsys.readouterr().err
    assert not log.exists()  # nothing written, the drive never enabled


def test_gate_refuses_another_rig(cert_path, tmp_path, capsys, rig):
    other = tmp_path / "stiffer.toml"
    rig.replace(**{"spring.c": 36000.0}).save(other)
    code, log = hil(tmp_path, "velocity:-3000", "60", "--certificate", str(cert_path), "--rig", str(other))
    assert code == 2
    assert "certifies a different rig" in capsys.readouterr().err
    # The same parameters written out again (other formatting) are the same rig.
    same = tmp_path / "same.toml"
    rig.save(same, header="re-saved copy")
    code, _ = hil(tmp_path / "b", "velocity:-3000", "60", "--certificate", str(cert_path), "--rig", str(same))
    assert code == 0


def test_gate_refuses_an_edited_certificate(cert_path, tmp_path, capsys):
    cert = json.loads(cert_path.read_text())
    cert["mass_range"] = [45.0, 200.0]
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(cert))
    code, _ = hil(tmp_path, "velocity:-3000", "60", "--certificate", str(edited))
    assert code == 2
    assert "edited after `qcar certify`" in capsys.readouterr().err


def test_gate_refuses_mu_at_or_above_one(tmp_path, capsys, rig):
    """What certify writes for a controller that is not robustly stable (e.g. R = -7000)."""
    analysis = dict(mass_range=[45.0, 125.0], param_unc=0.0, input_unc=0.05, lfr="reduced", mu_upper_peak=1.22,
                    mu_lower_peak=0.9, margin=0.82, critical_frequency=35.0, robustly_stable=False)
    path = tmp_path / "bad.json"
    certificate.save(certificate.make_certificate(rig, "test", "velocity:-7000", analysis), path)
    code, log = hil(tmp_path, "velocity:-7000", "60", "--certificate", str(path))
    assert code == 2
    assert "μ upper peak 1.22 >= 1" in capsys.readouterr().err
    assert not log.exists()


def test_gate_needs_a_certificate_or_no_gate(tmp_path, capsys):
    code, _ = hil(tmp_path, "velocity:-3000", "60")
    assert code == 2
    assert "--certificate" in capsys.readouterr().err


def test_certify_bad_input(tmp_path, capsys):
    assert main(["certify", "--controller", "passive", "--out", str(tmp_path / "x.json")]) == 2
    assert "the passive rig needs no certificate" in capsys.readouterr().err
    assert main(["certify", "--controller", "velocity:-3000", "--mass", "125:45",
                 "--out", str(tmp_path / "x.json")]) == 2
    assert "reversed" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    with pytest.raises(certificate.CertificateError, match="no such certificate"):
        certificate.load(tmp_path / "missing.json")

"""A campaign given a certificate verifies it as the HIL gate does (the same code,
qcar.certificate.verify) before any run or verdict: a false certificate re-signed by a trusted key
(R = -9000 over 45..125 kg with another gain's proof), one signed by an untrusted key, one edited
after signing, one with no trusted key given, one of another rig, an expired one, one of a
controller the campaign does not run, one at another Ts. Each is refused: exit 2, one line naming
the reason, no results directory."""
from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import pytest

import qcar
from qcar import certificate
from qcar.cli import main


def _forge(tmp_path, path, edit, key=None):
    """A copy of the certificate at ``path`` with ``edit(cert)`` applied, re-signed with ``key``."""
    cert = json.loads(path.read_text())
    edit(cert)
    if key is not None:
        cert = certificate.sign(cert["claims"], certificate.load_private_key(key))
    out = tmp_path / f"forged{len(list(tmp_path.glob('forged*')))}.json"
    out.write_text(json.dumps(cert))
    return out


def _false_gain(cert):
    """R = -9000 over the whole payload range, claimed with the light certificate's proof: the
    nonlinear rig is unstable at 45 kg for this gain (its limit there is about -7300)."""
    c = cert["claims"]
    c["controller"].update(gain=-9000.0, spec="velocity:-9000.0")
    c["uncertainty"].update(mass_range=[45.0, 125.0], param_unc=0.0)


def _expired(cert):
    past = datetime.now(timezone.utc) - timedelta(days=2)
    cert["claims"].update(created=(past - timedelta(days=1)).isoformat(timespec="seconds"),
                          valid_until=past.isoformat(timespec="seconds"))


def _refused(capsys, tmp_path, cert, says, trust=True, lab=None, rig=None):
    toml = tmp_path / "c.toml"
    head = f'certificate = "{cert}"\n' + (f'rig = "{rig}"\n' if rig else "")
    toml.write_text(head + '[struts]\nsamples = 0\n[roads]\nspecs = ["bump:0.05:0.5"]\n[run]\nduration = 2.0\n')
    code = main(["campaign", "run", str(toml), "--out", str(tmp_path / "res"), "--quiet",
                 *(["--trust", str(lab / "lab.pub")] if trust else [])])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("qcar campaign: error: certificate ") and says in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "res").exists()


def test_a_false_certificate_re_signed_by_a_trusted_key_is_refused_by_its_proof(tmp_path, certs, lab, capsys):
    forged = _forge(tmp_path, certs["light"], _false_gain, key=lab / "lab.key")
    _refused(capsys, tmp_path, forged, "the stored proof does not hold for this rig and controller", lab=lab)


@pytest.mark.parametrize("how, edit, key, says", [
    ("signed by an untrusted key", lambda c: None, "other.key", "is not valid for any trusted key"),
    ("edited after signing", _false_gain, None, "is not valid for any trusted key"),
    ("expired, re-signed", _expired, "lab.key", "expired: valid until"),
    ("claimed for another sample time", lambda c: c["claims"]["loop"].update(Ts=2e-3), "lab.key", "certifies Ts"),
])
def test_a_certificate_the_gate_refuses_runs_no_campaign(tmp_path, certs, lab, capsys, how, edit, key, says):
    forged = _forge(tmp_path, certs["light"], edit, key=None if key is None else lab / key)
    _refused(capsys, tmp_path, forged, says, lab=lab)


def test_a_certificate_without_a_trusted_key_runs_no_campaign(tmp_path, certs, lab, capsys):
    _refused(capsys, tmp_path, certs["light"], "no trusted key: give --trust KEY.pub", trust=False, lab=lab)


def test_a_certificate_of_another_rig_runs_no_campaign(tmp_path, certs, lab, capsys):
    rig = tmp_path / "stiffer.toml"
    rig.write_text(qcar.Params.testrig().replace(**{"spring.c": 40000.0}).to_toml())
    _refused(capsys, tmp_path, certs["light"], "certifies a different rig", lab=lab, rig=rig)


def test_a_certificate_of_a_controller_the_campaign_does_not_run_is_refused(tmp_path, certs, lab, capsys):
    toml = tmp_path / "c.toml"
    toml.write_text(f'certificate = "{certs["light"]}"\ncontrollers = ["velocity:-4000"]\n[struts]\nsamples = 0\n')
    assert main(["campaign", "run", str(toml), "--out", str(tmp_path / "res"), "--trust", str(lab / "lab.pub")]) == 2
    err = capsys.readouterr().err
    assert "it certifies 'velocity:-5000.0', which is none of the campaign's controllers ['velocity:-4000']" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "res").exists()


def test_report_verifies_the_certificate_too(tmp_path, certs, lab, capsys):
    """A campaign run with no certificate, reported against a forged one: refused, not counted."""
    toml = tmp_path / "c.toml"
    toml.write_text('controllers = ["velocity:-9000"]\n[masses]\nrange = [45, 125]\n[struts]\nsamples = 0\n'
                    '[roads]\nspecs = ["bump:0.05:0.5"]\n[run]\nduration = 2.0\n')
    assert main(["campaign", "run", str(toml), "--out", str(tmp_path / "res"), "--quiet"]) == 0
    capsys.readouterr()
    forged = _forge(tmp_path, certs["light"], _false_gain, key=lab / "lab.key")
    assert main(["campaign", "report", str(tmp_path / "res"), "--certificate", str(forged),
                 "--trust", str(lab / "lab.pub")]) == 2
    err = capsys.readouterr().err
    assert "the stored proof does not hold" in err and len(err.strip().splitlines()) == 1

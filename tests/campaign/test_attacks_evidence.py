"""Nonlinear evidence attacked: a certificate whose evidence is of another controller (a real
campaign's), of another rig, of a narrower mass range, holds a limit-cycle run, or was edited
after signing; a certificate without evidence, or with too few runs or too small bumps, at a rig
that requires more. The gate refuses each before the drive is enabled (exit 2, one line naming the
reason and, for a requirement, the gate file's setting, no log); ``qcar certify`` refuses to sign
evidence the gate would refuse, before its analysis runs."""
from __future__ import annotations

import json

import pytest

import qcar
from qcar import campaign, certificate
from qcar.campaign.evidence import evidence_claims
from qcar.cli import main
from qcar.plant.controllers import VelocityFeedback
from qcar.plant.run import SafetyLimits
from qcar.uncertainty import UncertaintySpec

P = qcar.Params.testrig()


@pytest.fixture(scope="module")
def other_runs(tmp_path_factory):
    """A real campaign over the light set of two controllers (-5000 and -4000), 8 corners on a 5 cm
    bump each, and one of the heavy set (R = -14000, 124..125 kg) whose runs end in a limit cycle."""
    d = tmp_path_factory.mktemp("other")
    light = campaign.from_dict({"name": "two", "controllers": ["velocity:-5000", "velocity:-4000"],
                                "masses": {"range": [45.0, 85.0]}, "struts": {"param_unc": 0.4, "samples": 0},
                                "roads": {"specs": ["bump:0.05:0.5"]}, "run": {"duration": 2.0}})
    heavy = campaign.from_dict({"name": "heavy", "controllers": ["velocity:-14000"],
                                "masses": {"range": [124.0, 125.0]}, "struts": {"samples": 0},
                                "roads": {"specs": ["bump:0.05:0.5"]}, "run": {"duration": 2.0}})
    with campaign.connect("local", workers=1) as client:
        campaign.run(light, d / "two", client=client, progress=False)
        campaign.run(heavy, d / "heavy", client=client, progress=False)
    return d


def _a_good_verdict(ev) -> str:
    return "settled" if ev["verdicts"]["settled"] else "decaying"


def _forged(tmp_path, cert_path, edit, key):
    cert = json.loads(cert_path.read_text())
    edit(cert["claims"]["evidence"])
    if key is not None:
        cert = certificate.sign(cert["claims"], certificate.load_private_key(key))
    out = tmp_path / f"forged{len(list(tmp_path.glob('forged*')))}.json"
    out.write_text(json.dumps(cert))
    return out


def _hil_refused(capsys, tmp_path, rig, cert, says):
    log = tmp_path / "log"
    code = main(["hil", "--rig", str(rig), "--controller", "velocity:-5000", "--mass", "60", "--duration", "0.2",
                 "--certificate", str(cert), "--log-dir", str(log), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("qcar hil: error: --certificate: ") and says in err, err
    assert len(err.strip().splitlines()) == 1
    assert not log.exists()


def test_evidence_of_another_controller_is_refused(tmp_path, capsys, evidenced, evidence_rig, lab, other_runs):
    block = evidence_claims(other_runs / "two", VelocityFeedback(-4000.0))   # a real campaign's, R = -4000
    forged = _forged(tmp_path, evidenced[0], lambda ev: (ev.clear(), ev.update(block)), lab / "lab.key")
    _hil_refused(capsys, tmp_path, evidence_rig, forged, "the nonlinear evidence is of another controller "
                 "('velocity:-4000.0', the certificate's is 'velocity:-5000.0')")


@pytest.mark.parametrize("how, edit, says", [
    ("of another rig", lambda ev: ev["rig"].update(
        params_sha256=certificate.rig_digest(P.replace(**{"spring.c": 40000.0}))),
     "the nonlinear evidence is of another rig"),
    ("of a narrower mass range", lambda ev: ev["uncertainty"].update(mass_range=[45.0, 65.0]),
     "the nonlinear evidence samples m_C in [45, 65] kg, the certificate claims [45, 85] kg"),
    ("of a narrower strut band", lambda ev: ev["uncertainty"].update(param_unc=0.1),
     "the nonlinear evidence's param_unc = 0.1, the certificate's 0.4"),
    ("with a limit-cycle run", lambda ev: ev["verdicts"].update(
        {_a_good_verdict(ev): ev["verdicts"][_a_good_verdict(ev)] - 1, "limit cycle": 1}),
     "holds runs that did not settle or decay (1 limit cycle of 54 runs)"),
    ("whose counts do not add up", lambda ev: ev.update(runs=540),
     "the nonlinear evidence's verdicts add up to 54, not its 540 runs"),
    ("without a corner", lambda ev: ev["sampling"].update(corners=0, samples=18),
     "the nonlinear evidence ran no corner of the certified set"),
    ("with a count that is no integer", lambda ev: ev.update(runs="54"),
     "claims.evidence.runs = '54': must be an integer in [1, "),
    ("with an entry of its own", lambda ev: ev.update(trusted=True), "claims.evidence: must have exactly the entries"),
])
def test_evidence_edited_and_re_signed_by_a_trusted_key_is_refused(tmp_path, capsys, evidenced, evidence_rig, lab,
                                                                   how, edit, says):
    _hil_refused(capsys, tmp_path, evidence_rig, _forged(tmp_path, evidenced[0], edit, lab / "lab.key"), says)


def test_evidence_edited_and_not_re_signed_is_refused(tmp_path, capsys, evidenced, evidence_rig):
    forged = _forged(tmp_path, evidenced[0], lambda ev: ev["verdicts"].update(settled=0), None)
    _hil_refused(capsys, tmp_path, evidence_rig, forged, "is not valid for any trusted key")


@pytest.mark.parametrize("min_runs, bump, says", [
    (1000, 0.05, "the nonlinear evidence has 54 runs; this rig requires at least 1000 (`[require] min_runs` in "),
    (20, 0.1, "the nonlinear evidence's largest bump is 0.05 m; this rig requires roads up to at least 0.1 m (`[require] max_bump_m` in "),
])
def test_evidence_short_of_the_rigs_requirement_is_refused(tmp_path, capsys, evidenced, gated_rig, min_runs, bump,
                                                          says):
    rig = gated_rig(tmp_path, "strict", min_runs, bump)
    _hil_refused(capsys, tmp_path, rig, evidenced[0], says + str(tmp_path / "strict.gate.toml"))


def test_a_certificate_without_evidence_is_refused_where_the_rig_requires_it(tmp_path, capsys, evidence_rig, lab):
    """The same set certified without --evidence: the gate names the setting that requires it."""
    plain = tmp_path / "plain.json"
    key = certificate.load_private_key(lab / "lab.key")
    spec = UncertaintySpec(m_range=(45.0, 85.0), eta_c=0.4, eta_d=0.4, input_unc=0.05, friction=True)
    certificate.save(certificate.certify(P, str(evidence_rig), -5000.0, spec, 1e-3, 20, SafetyLimits(), key), plain)
    _hil_refused(capsys, tmp_path, evidence_rig, plain, "carries no nonlinear evidence (claims.evidence); this rig "
                 f"requires it (`[require] nonlinear_evidence` in {evidence_rig.with_suffix('.gate.toml')})")


def test_certify_at_a_rig_that_requires_evidence_refuses_before_its_analysis(evidence_rig, lab, tmp_path, capsys,
                                                                            monkeypatch):
    from qcar.certificate import produce

    monkeypatch.setattr(produce, "analyse", lambda *a: pytest.fail("the analysis ran"))
    assert main(["certify", "--controller", "velocity:-5000", "--mass", "45:85", "--param-unc", "0.4", "--freqs", "20",
                 "--rig", str(evidence_rig), "--key", str(lab / "lab.key"), "--out", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err
    assert "this rig's gate would refuse the certificate: carries no nonlinear evidence" in err
    assert f"`[require] nonlinear_evidence` in {evidence_rig.with_suffix('.gate.toml')}" in err
    assert "nothing signed" in err and not (tmp_path / "c.json").exists()


def test_certify_refuses_evidence_of_a_limit_cycle_before_its_analysis(other_runs, lab, monkeypatch):
    """R = -14000 on 124..125 kg: proved on the friction-free model, but its campaign's runs end in a
    limit cycle; certify refuses to attach that evidence (and never starts the μ analysis)."""
    from qcar.certificate import produce

    block = evidence_claims(other_runs / "heavy", VelocityFeedback(-14000.0))
    assert block["verdicts"]["limit cycle"] == block["runs"] == 2
    monkeypatch.setattr(produce, "analyse", lambda *a: pytest.fail("the analysis ran"))
    spec = UncertaintySpec(m_range=(124.0, 125.0), input_unc=0.05, friction=False)
    with pytest.raises(certificate.CertificateError) as e:
        certificate.certify(P, "built-in test rig", -14000.0, spec, 1e-3, 20, SafetyLimits(),
                            certificate.load_private_key(lab / "lab.key"), evidence=block)
    assert "the nonlinear evidence is refused: the nonlinear evidence holds runs that did not settle or decay " \
           "(2 limit cycle of 2 runs)" in str(e.value)


@pytest.mark.parametrize("controller, unc, says", [
    ("velocity:-5000", "0.5", "the nonlinear evidence's param_unc = 0.4, the certificate's 0.5"),
    ("velocity:-3000", "0.4", "the controller to certify, 'velocity:-3000.0', which is none of the campaign's "
                              "controllers ['velocity:-5000', 'velocity:-4000']"),
])
def test_certify_refuses_a_campaign_of_another_set_or_controller(other_runs, lab, evidence_rig, tmp_path, capsys,
                                                                 controller, unc, says):
    assert main(["certify", "--controller", controller, "--mass", "45:85", "--param-unc", unc, "--freqs", "20",
                 "--rig", str(evidence_rig), "--key", str(lab / "lab.key"), "--out", str(tmp_path / "c.json"),
                 "--evidence", str(other_runs / "two")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qcar certify: error: ") and says in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "c.json").exists()

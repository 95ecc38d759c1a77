"""Nonlinear evidence at the gate: ``qcar certify --evidence`` attaches a campaign's verdict of the
same controller on the nonlinear rig to the certificate (signed with the claims), and a rig whose
RIG.gate.toml requires it lets the drive on only with it. A real campaign (LocalCluster, the C++
verdict of every run), a real certificate, a real gated HIL run."""
from __future__ import annotations

import json
from collections import Counter

import pytest

import qcar
from qcar import campaign, certificate
from qcar.certificate import Policy
from qcar.cli import main


def test_the_evidence_in_the_claims_is_the_campaign_counted(evidenced, evidence_rig):
    cert_path, res = evidenced
    cert = certificate.load(cert_path)
    ev, claims = cert["claims"]["evidence"], cert["claims"]
    rows = [r for r in campaign.read_results(res).to_pylist() if r["controller"] == "velocity:-5000"]
    assert ev["runs"] == len(rows) == (8 + 4) * 3
    assert ev["verdicts"] == {k: Counter(r["verdict"] for r in rows).get(k, 0) for k in certificate.VERDICTS}
    assert ev["verdicts"]["limit cycle"] == ev["verdicts"]["growing"] == ev["verdicts"]["diverged"] == 0
    assert ev["sampling"] == {"samples": 4, "corners": 8, "seed": 7}
    assert {r["m_C"] for r in rows if r["corner"]} == {45.0, 85.0}
    assert [r["spec"] for r in ev["roads"]] == ["bump:0.01:0.5", "bump:0.05:0.5", "iso8608:C"]
    assert [r["seed"] for r in ev["roads"]] == [None, None, 1]
    road = qcar.roads.parse_road_spec("bump:0.05:0.5", duration=2.0)
    assert ev["roads"][1]["peak_m"] == float(max(abs(road.z))) and 0.049 < ev["max_bump_m"] <= 0.05
    assert ev["controller"] == claims["controller"] and ev["rig"]["params_sha256"] == claims["rig"]["params_sha256"]
    assert ev["uncertainty"] == {k: claims["uncertainty"][k] for k in ("mass_range", "param_unc", "input_unc", "lfr")}
    assert ev["campaign"]["digest"] == campaign.read_campaign(res)["digest"]


def test_a_certificate_with_evidence_passes_a_gate_that_requires_it(evidenced, evidence_rig, tmp_path):
    cert_path, _ = evidenced
    log = tmp_path / "log"
    assert main(["hil", "--rig", str(evidence_rig), "--controller", "velocity:-5000", "--mass", "60", "--duration",
                 "0.2", "--certificate", str(cert_path), "--log-dir", str(log), "--quiet"]) == 0
    verified = json.loads((log / "summary.json").read_text())["gate"]["verified"]
    [line] = [v for v in verified if v.startswith("nonlinear evidence")]
    assert "required by" in line and "36 runs" in line and "no limit cycle" in line


def test_certify_says_what_evidence_it_signed(evidenced, capsys, lab, evidence_rig, tmp_path):
    """The same evidence again, without re-running the campaign (the results directory is finished)."""
    _, res = evidenced
    out = tmp_path / "again.json"
    assert main(["certify", "--controller", "velocity:-5000", "--mass", "45:85", "--param-unc", "0.4", "--freqs",
                 "20", "--rig", str(evidence_rig), "--key", str(lab / "lab.key"), "--out", str(out),
                 "--evidence", str(res)]) == 0
    text = capsys.readouterr().out
    assert "nonlinear evidence: 36 runs (8 corners, 4 samples, 3 roads, bumps up to 0.05 m)" in text
    assert "no limit cycle" in text and "accepts it" in text
    assert certificate.load(out)["claims"]["evidence"] == certificate.load(evidenced[0])["claims"]["evidence"]


def test_the_default_gate_does_not_require_evidence(rig):
    policy = Policy.for_rig(rig)
    assert policy.require_evidence is False and policy.min_evidence_runs == 0


@pytest.mark.parametrize("text, says", [
    ("[require]\nmin_runs = 10\n", "[require] min_runs without nonlinear_evidence = true"),
    ("[require]\nnonlinear_evidence = 1\n", "require.nonlinear_evidence = 1: must be true or false"),
    ("[require]\nnonlinear_evidence = true\nmin_runs = 0\n", "require.min_runs = 0: must be an integer in [1,"),
    ("[require]\nnonlinear_evidence = true\nmax_bump_m = 2.0\n", "require.max_bump_m = 2.0: must be a finite number"),
    ("[require]\nruns = 3\n", "[require] runs: unknown; allowed: max_bump_m, min_runs, nonlinear_evidence"),
])
def test_a_bad_require_table_names_the_entry(tmp_path, rig, text, says):
    (tmp_path / "r.toml").write_text(rig.to_toml())
    (tmp_path / "r.gate.toml").write_text(text)
    with pytest.raises(certificate.CertificateError) as e:
        Policy.for_rig(rig, tmp_path / "r.toml")
    assert says in str(e.value) and str(tmp_path / "r.gate.toml") in str(e.value)

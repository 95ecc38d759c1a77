"""Nonlinear evidence at the gate: ``qcar certify --evidence`` attaches a campaign's verdict of the
same controller on the nonlinear rig to the certificate (signed with the claims), and a rig whose
RIG.gate.toml requires it lets the drive on only with it. A real campaign (LocalCluster, the C++
verdict of every run), a real certificate, a real gated HIL run."""
from __future__ import annotations

import dataclasses
import json
from collections import Counter

import pytest

import qcar
from qcar import campaign, certificate
from qcar.certificate import Policy
from qcar.cli import main
from qcar.plant.controllers import Passive, VelocityFeedback

P = qcar.Params.testrig()


def test_the_evidence_in_the_claims_is_the_campaign_counted(evidenced, evidence_rig):
    cert_path, res = evidenced
    cert = certificate.load(cert_path)
    ev, claims = cert["claims"]["evidence"], cert["claims"]
    rows = [r for r in campaign.read_results(res).to_pylist() if r["controller"] == "velocity:-5000"]
    assert ev["runs"] == len(rows) == (16 + 2) * 3
    assert ev["verdicts"] == {k: Counter(r["verdict"] for r in rows).get(k, 0) for k in certificate.VERDICTS}
    assert ev["verdicts"]["limit cycle"] == ev["verdicts"]["growing"] == ev["verdicts"]["diverged"] == 0
    assert ev["sampling"] == {"samples": 2, "corners": 16, "seed": 7, "input": True}
    assert {r["m_C"] for r in rows if r["corner"]} == {45.0, 85.0}
    assert sorted({r["input_gain"] for r in rows if r["corner"]}) == pytest.approx([0.95, 1.05], abs=1e-15)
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
    assert "required by" in line and "54 runs" in line and "input uncertainty sampled" in line and "no limit cycle" in line


def test_certify_says_what_evidence_it_signed(evidenced, capsys, lab, evidence_rig, tmp_path):
    """The same evidence again, without re-running the campaign (the results directory is finished)."""
    _, res = evidenced
    out = tmp_path / "again.json"
    assert main(["certify", "--controller", "velocity:-5000", "--mass", "45:85", "--param-unc", "0.4", "--freqs",
                 "20", "--rig", str(evidence_rig), "--key", str(lab / "lab.key"), "--out", str(out),
                 "--evidence", str(res)]) == 0
    text = capsys.readouterr().out
    assert "nonlinear evidence: 54 runs (16 corners, 2 samples, input sampled, 3 roads, bumps up to 0.05 m)" in text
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


def test_a_sampled_input_gain_is_one_more_corner_axis_and_scales_every_command():
    """[struts] sample_input: the input uncertainty as a static gain 1 + 0.05 delta_in, a corner axis
    of its own (16 corners) and a draw from a generator of its own (the strut draws stay usample's);
    a chunk's runs are simulate_batch's with the gain times R, named by the controller they test."""
    from qcar.campaign.runner import run_chunk

    camp = campaign.from_dict({"controllers": ["velocity:-5000", "passive"], "masses": {"range": [45, 85]},
                               "struts": {"param_unc": 0.4, "samples": 3, "seed": 5, "sample_input": True},
                               "roads": {"specs": ["bump:0.05:0.5"]}, "run": {"duration": 1.0}})
    ch, ref = campaign.chunks(camp), campaign.chunks(dataclasses.replace(camp, sample_input=False))
    assert (len(ch), len(ref)) == (16 + 3, 8 + 3)
    assert [(c.m_C, c.c_C0, c.d_C0) for c in ch[16:]] == [(c.m_C, c.c_C0, c.d_C0) for c in ref[8:]]
    assert sorted((c.m_C, c.c_C0, c.d_C0) for c in ch[:16]) == sorted(2 * [(c.m_C, c.c_C0, c.d_C0) for c in ref[:8]])
    assert sorted({c.delta_in for c in ch[:16]}) == [-1.0, 1.0]
    assert all(c.input_gain == 1 + 0.05 * c.delta_in and -1 < c.delta_in < 1 for c in ch[16:])
    assert len({c.delta_in for c in ch[16:]}) == 3
    c, roads = ch[16], campaign.build_roads(camp)
    rows = run_chunk(P, c, [VelocityFeedback(-5000.0), Passive()], roads, camp).to_pylist()
    ps = campaign.sample_params(P, c.m_C, c.c_C0, c.d_C0)
    want = qcar.simulate_batch(ps, [c.m_C], [VelocityFeedback(-5000.0 * c.input_gain), Passive()],
                               [r for _, _, r in roads], t_end=1.0, threads=1, progress=None,
                               settle=camp.settle).rows()
    unscaled = qcar.simulate_batch(ps, [c.m_C], [VelocityFeedback(-5000.0)], [r for _, _, r in roads], t_end=1.0,
                                   threads=1, progress=None, settle=camp.settle).rows()
    assert [r["controller"] for r in rows] == ["velocity:-5000", "passive"]
    assert all(r["input_gain"] == c.input_gain for r in rows)
    for a, b in zip(rows, want):
        for k in ("rms_acc", "rms_z_C", "max_abs_F_act", "verdict", "decay_rate", "stable"):
            assert a[k] == b[k], k    # bit for bit
    assert rows[0]["max_abs_F_act"] != unscaled[0]["max_abs_F_act"]


def test_sample_input_is_refused_for_a_state_space_controller():
    with pytest.raises(campaign.CampaignError) as e:
        campaign.from_dict({"controllers": ["rig/controllers/example_ss.toml"], "masses": {"range": [45, 125]},
                            "struts": {"sample_input": True}})
    assert "[struts] sample_input: the input gain is sampled for velocity feedback" in str(e.value)

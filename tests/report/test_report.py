"""qcar report: each input's kind told from its contents, each section's numbers checked against
another reader of the same files (python-can's log reader, qcar campaign report, the certificate's
own claims), bad input as one line with nothing written, and the notebook views of the result
objects."""
from __future__ import annotations

import json
import math
import os
import shutil

import can
import numpy as np
import pytest

import qcar
from helpers import one_line_error, run_qcar
from qcar import report
from qcar.report import certificate as rcert
from qcar.report import hil as rhil
from qcar.report.figures import thin
from report.artifacts import GAIN, artifacts

SYNTH = "rig/controllers/mu_synth.toml"


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    return artifacts(tmp_path_factory)


def test_each_kind_is_told_from_its_contents_not_its_name(made, tmp_path):
    renamed = tmp_path / "looks-like.toml"
    shutil.copy(made.cert, renamed)
    assert report.detect(renamed) == "certificate"
    assert report.detect(made.campaign) == "campaign"
    assert report.detect(made.hil) == "hil"
    synth = tmp_path / "synth.json"
    shutil.copy(SYNTH, synth)
    assert report.detect(synth) == "synthesis"
    mapfile = tmp_path / "m.txt"
    mapfile.write_text(json.dumps({"road": "bump", "nonlinear": [], "mu": []}))
    assert report.detect(mapfile) == "stability map"


def _write(path, text):
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return path


@pytest.mark.parametrize("make, says", [
    (lambda d: d / "missing", "no such file or directory"),
    (lambda d: _write(d / "x.json", '{"format": "something-else/1"}'), "JSON with format 'something-else/1'"),
    (lambda d: _write(d / "e" / "a.txt", "").parent, "neither campaign.json and chunks/ nor summary.json (holds a.txt)"),
    (lambda d: _write(d / "c.toml", open("rig/controllers/example_ss.toml").read()),
     "a controller file without a synthesis's [provenance]"),
    (lambda d: _write(d / "r" / "summary.json", "{}").parent, "not the summary of a qcar hil run"),
    (lambda d: os.mkfifo(d / "fifo") or d / "fifo", "not a regular file or directory"),
])
def test_anything_else_is_one_line_naming_it_and_nothing_is_written(tmp_path, capsys, make, says):
    src = make(tmp_path)
    out = tmp_path / "r.html"
    code, _, err = run_qcar(capsys, "report", src, "--out", out)
    one_line_error(code, err, str(src), says)
    assert not out.exists()


def test_a_bad_output_is_refused_before_any_work(made, tmp_path, capsys):
    code, _, err = run_qcar(capsys, "report", made.cert, "--out", tmp_path / "r.png")
    one_line_error(code, err, "name it .html")
    code, _, err = run_qcar(capsys, "report", made.cert, "--out", tmp_path / "no" / "r.html")
    one_line_error(code, err, "--out")


def test_the_certificate_section_reanalyses_what_the_claims_say(made):
    claims = json.loads(made.cert.read_text())["claims"]
    p = rcert.find_rig(claims, made.cert.parent)
    assert p is not None and qcar.certificate.rig_digest(p) == claims["rig"]["params_sha256"]
    a = rcert.reanalyse(claims, p, rcert.find_controller(claims, made.cert.parent))
    # the same analysis as qcar certify's: the peaks it signed, to the last digit
    assert a.mu_upper_peak == claims["result"]["mu_upper_peak"]
    assert a.mu_lower_peak == claims["result"]["mu_lower_peak"]
    assert len(a.omega) >= claims["analysis"]["freqs"]
    # the proof's intervals, as drawn: contiguous from 0 to infinity, each bound at most the claimed peak
    ivs = sorted(rcert.proved_intervals(claims))
    assert ivs[0][0] == 0.0 and math.isinf(max(hi for _, hi, _ in ivs))
    reach = ivs[0][1]
    for lo, hi, _ in ivs[1:]:              # no gap: each interval starts where the ones before reach
        assert lo <= reach * (1 + 1e-12), (lo, reach)
        reach = max(reach, hi)
    assert max(beta for _, _, beta in ivs) <= claims["result"]["mu_upper_peak"] * (1 + 1e-12)
    # the upper curve lies below the proved bound of every interval it falls in
    for w, up in zip(a.omega, a.upper):
        bound = min(beta for lo, hi, beta in ivs if lo <= w <= hi)
        assert up <= bound * (1 + 1e-9), (w, up, bound)
    sec = report.read(made.cert)
    assert sec.ok is True and "robustly stable" in sec.verdict
    body = sec.body()
    assert "stored proof re-verified" in body
    assert f"{a.worst['m_C']:.4g}" in body and "kg" in body and "N s/m" in body


def test_a_state_space_certificate_is_drawn_on_the_unit_circle_up_to_nyquist(made, tmp_path, capsys):
    """Its proof's intervals are stored in nu = tan(theta / 2): drawn as frequencies, they cover
    [0, pi / Ts] without a gap, and the re-analysed curve (the controller file found by the digest
    the claims name) lies below them."""
    cert = tmp_path / "ss.json"
    # friction-free: the screening's error disc does not certify the example over 45-125 kg; at a rig
    # whose gate file takes a friction-free proof (the default gate requires the screening)
    qcar.Params.testrig().save(tmp_path / "rig.toml")
    (tmp_path / "rig.gate.toml").write_text('weaker_than_defaults = true\n[minimum]\nfriction = "none"\n')
    code, _, err = run_qcar(capsys, "certify", "--controller", "rig/controllers/example_ss.toml", "--freqs", "20",
                            "--friction", "off", "--rig", tmp_path / "rig.toml", "--key", made.keys / "lab.key",
                            "--out", cert)
    assert code == 0, err
    claims = json.loads(cert.read_text())["claims"]
    Ts = claims["loop"]["Ts"]
    ivs = sorted(rcert.proved_intervals(claims))
    assert ivs[0][0] == 0.0 and max(hi for _, hi, _ in ivs) == pytest.approx(math.pi / Ts, rel=1e-12)
    reach = ivs[0][1]
    for lo, hi, _ in ivs[1:]:
        assert lo <= reach * (1 + 1e-12), (lo, reach)
        reach = max(reach, hi)
    p = rcert.find_rig(claims, cert.parent)
    ctrl = rcert.find_controller(claims, cert.parent)
    assert ctrl is not None and qcar.certificate.controller_digest(ctrl) == claims["controller"]["sha256"]
    a = rcert.reanalyse(claims, p, ctrl)
    assert a.mu_upper_peak == claims["result"]["mu_upper_peak"]
    for w, up in zip(a.omega, a.upper):
        assert up <= min(beta for lo, hi, beta in ivs if lo <= w <= hi) * (1 + 1e-9)
    assert "unit circle" in report.read(cert).verdict


def test_a_certificate_of_another_rig_shows_its_claims_and_says_why_no_curves(made, tmp_path):
    cert = json.loads(made.cert.read_text())
    cert["claims"]["rig"]["params_sha256"] = "0" * 64
    forged = tmp_path / "other-rig.json"
    forged.write_text(json.dumps(cert))
    sec = report.read(forged)
    assert any("is not at hand" in n for n in sec.notes)
    assert len(sec.figures) == 1 and len(sec.figures[0].data) == 1     # the proved intervals only


def test_the_hil_section_counts_the_frames_python_can_reads(made):
    counts = rhil.frames_per_id(made.hil / "bus.log")
    truth = {}
    with can.LogReader(str(made.hil / "bus.log")) as reader:
        for msg in reader:
            truth[msg.arbitration_id] = truth.get(msg.arbitration_id, 0) + 1
    assert {k: v[0] for k, v in counts.items()} == truth
    summary = json.loads((made.hil / "summary.json").read_text())
    assert sum(truth.values()) == summary["bus_frames_logged"]
    plant = rhil.read_signals(made.hil / "signals_plant.csv")
    states = rhil.drive_states(plant["statusword"])
    assert "OPERATION_ENABLED" in states and states[-1] != "OPERATION_ENABLED"   # enabled, then stopped
    sec = report.read(made.hil)
    assert sec.ok is True and sec.verdict.startswith("completed")
    assert "gate passed: certificate verified" in sec.body()


def test_a_run_that_ended_in_a_fault_shows_it(tmp_path, capsys):
    log = tmp_path / "run"
    code, _, _ = run_qcar(capsys, "hil", "--controller", "velocity:-60000", "--no-gate", "--duration", "0.5",
                          "--log-dir", log, "--quiet")
    assert code == 3                                       # a fault: the command beyond the force limit
    summary = json.loads((log / "summary.json").read_text())
    sec = report.read(log)
    assert sec.ok is False and sec.verdict.startswith(f"fault after {summary['sim_time_s']:.4g} s")
    body = sec.body()
    assert "gate: not checked (--no-gate)" in body
    for fault in summary["faults"]:
        assert fault["kind"] in body and fault["code"] in body


def test_a_campaign_whose_certificate_is_gone_still_shows_its_cases(made, monkeypatch):
    from qcar.campaign import CampaignError
    from qcar.campaign import verdict as V

    def gone(path):
        raise CampaignError(f"{path}: no such file")

    monkeypatch.setattr(V, "certificate_facts", gone)
    sec = report.read(made.campaign, trust=(made.keys / "lab.pub",))
    assert sec.ok is None and "no certificate to judge them against" in sec.verdict
    assert any("no such file" in n for n in sec.notes)
    assert sum(len(t.x) for t in sec.figures[0].data) == len(qcar.campaign.read_results(made.campaign))


def test_the_campaign_section_agrees_with_qcar_campaign_report(made, capsys):
    code, out, _ = run_qcar(capsys, "campaign", "report", made.campaign, "--json",
                            "--trust", made.keys / "lab.pub")
    assert code == 0
    v = json.loads(out)
    sec = report.read(made.campaign, trust=(made.keys / "lab.pub",))
    ins = v["inside"]
    held = "as certified" if ins["stable"] == ins["cases"] else "the certificate is contradicted"
    assert sec.verdict.startswith(f"{ins['stable']} of {ins['cases']} cases stable inside the certified set: {held}")
    assert sec.ok is (ins["stable"] == ins["cases"])
    marks = sum(len(t.x) for t in sec.figures[0].data)
    assert marks == v["cases"]                       # every case on the map, once


def test_the_synthesis_section_is_its_provenance(tmp_path):
    import tomllib

    prov = tomllib.loads(open(SYNTH).read())["provenance"]
    sec = report.read(SYNTH)
    assert sec.ok is (prov["mu_rs_upper"] < 1 and prov["mu_rp_upper"] < 1)
    its = [f for f in sec.figures if f.layout.title.text == "Iterations"][0]
    assert list(its.data[0].y) == prov["gamma"] and list(its.data[1].y) == prov["mu_iterations"]
    assert any(f.layout.title.text.startswith("Weights") for f in sec.figures)


def test_the_stability_map_section_draws_the_limits(tmp_path):
    data = {"road": "bump:0.05:0.5", "nonlinear": [{"m_C": 45.0, "R_stable": -7300.0, "R_unstable": -7400.0},
                                                   {"m_C": 125.0, "R_stable": -20000.0, "R_unstable": None}],
            "mu": [{"m_range": [45.0, 85.0], "R_stable": -5500.0}]}
    path = tmp_path / "map.json"
    path.write_text(json.dumps(data))
    sec = report.read(path)
    fig = sec.figures[0]
    assert list(fig.data[0].y) == [-7300.0, -20000.0]
    assert list(fig.data[1].y) == [-7400.0, -20000.0]     # no unstable gain found: the band closes there
    assert list(fig.data[2].x) == [45.0, 85.0]


def test_the_command_writes_one_page_with_plotly_inside(made, tmp_path, capsys):
    out = tmp_path / "r.html"
    code, text, err = run_qcar(capsys, "report", made.cert, made.campaign, made.hil, "--out", out)
    assert code == 0, err
    assert f"wrote {out} (3 sections" in text
    page = out.read_text()
    from plotly.offline import get_plotlyjs

    assert get_plotlyjs() in page and page.count("<script src=") == 0
    assert "Content-Security-Policy" in page and "default-src 'none'" in page
    assert [s in page for s in ('data-kind="certificate"', 'data-kind="campaign"', 'data-kind="hil"')] == [True] * 3


def test_thinning_keeps_every_extreme_in_order():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 10, 200_001)
    y = rng.normal(size=t.size)
    y[123_457] = 50.0                                    # a spike a stride would miss
    x2, y2 = thin(t, y, 4000)
    assert len(x2) <= 4000 and np.all(np.diff(x2) > 0)
    assert y2.max() == 50.0 and y2.min() == y.min()
    short = np.arange(10.0)
    assert np.array_equal(thin(short, short)[1], short)


def test_result_objects_show_themselves_in_a_notebook(rig):
    res = qcar.simulate(rig, 45.0, road=qcar.roads.parse_road_spec("bump:0.05:0.5", duration=1.0),
                        controller=GAIN, t_end=1.0)
    page = res._repr_html_()
    assert res.verdict_text() in page and page.count("<svg") == 2 and "<script" not in page
    from qcar import uncertainty as U

    spec = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.0, eta_d=0.0, input_unc=0.05)
    a = U.analyse_gain(rig, spec, -3000.0, freqs=20)
    page = a._repr_html_()
    assert ("robustly stable" if a.robustly_stable else "NOT robustly stable") in page
    assert f"{a.mu_upper_peak:.4g}" in page and "<svg" in page and "N s/m" in page
    from qcar.compare import compare

    comparison = compare(rig, ["passive", GAIN], [45.0], roads=["bump:0.05:0.5"], seeds=(1,),
                                      duration=1.0, keep_signals=False)
    page = comparison._repr_html_()
    assert page.count("<tr>") == 1 + len(comparison.table)
    sec = report.read(SYNTH)
    assert "plotly" in sec._repr_html_().lower()


def test_a_synthesis_result_shows_its_iterations():
    from qcar.synthesis.design import SynthResult
    from qcar.synthesis.dk import DKIteration
    from qcar.synthesis.export import DiscreteMu

    its = [DKIteration(0.55, 1.18, 0, 19, 1.0), DKIteration(1.5, 1.31, 4, 23, 2.0)]
    w = np.array([1.0, 10.0])
    check = DiscreteMu(0.6, 0.6, 0.92, 0.92, w, (w, w, w), (w, w, w))
    r = SynthResult("dk", its, its[0], None, None, 10, 19, 1.2, 6.8, check=check)
    page = r._repr_html_()
    assert page.count("<tr>") == 1 + len(its) + 4 and "RS μ 0.6, RP μ 0.92" in page

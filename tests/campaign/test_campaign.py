"""qcar campaign: Dask campaigns equal in-process batches, survive a killed worker, resume, and
give the certificate's verdict. Small campaigns (a few cases of a few seconds), 127.0.0.1 only."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import qcar
from qcar import campaign
from qcar import uncertainty as U
from qcar.campaign.stability import nonlinear_limit
from qcar.cli import main
from qcar.robust import usample

P = qcar.Params.testrig()
QCAR = str(Path(sys.executable).with_name("qcar"))


def _camp(**over):
    data = {"name": "t", "controllers": ["velocity:-5000", "passive"], "masses": {"range": [45, 125]},
            "struts": {"param_unc": 0.4, "samples": 3, "seed": 5},
            "roads": {"specs": ["iso8608:C", "bump:0.05:0.5"], "seeds": [1, 2]}, "run": {"duration": 1.0}}
    for k, v in over.items():
        data[k] = {**data.get(k, {}), **v} if isinstance(v, dict) else v
    return campaign.from_dict(data)


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory):
    """One small campaign on LocalCluster(2 worker processes, 127.0.0.1)."""
    camp = _camp()
    out = tmp_path_factory.mktemp("campaign") / "res"
    with campaign.connect("local", workers=2) as client:
        info = {"workers": list(client.scheduler_info()["workers"]), "pids": set(client.run(os.getpid).values())}
        res = campaign.run(camp, out, client=client, progress=False)
    return camp, out, res, info


def test_localcluster_results_equal_in_process_simulate_batch(cluster_run):
    camp, out, res, info = cluster_run
    workers = info["workers"]
    assert len(workers) == 2 and all(a.startswith("tcp://127.0.0.1:") for a in workers)
    assert len(info["pids"] | {os.getpid()}) == 3  # two worker processes besides this one
    table = campaign.read_results(out).to_pylist()
    assert len(table) == res["cases"] == 11 * 2 * 3  # (8 corners + 3 draws) x 2 controllers x 3 roads
    assert [r["case_id"] for r in table] == list(range(len(table)))
    # the draws are qcar.robust.usample's of the same uncertain plant (delta_TP, delta_c, delta_d)
    spec = U.UncertaintySpec(m_range=(45, 125), eta_c=0.4, eta_d=0.4, input_unc=0.05)
    draws = [v for _, v in usample(U.plant_lfr(P, spec, "reduced").sys, 3, seed=5)]
    roads = [qcar.roads.parse_road_spec(s, duration=1.0, seed=k) for s, k in
             (("iso8608:C", 1), ("iso8608:C", 2), ("bump:0.05:0.5", 1))]
    for chunk in range(11):
        rows = [r for r in table if r["chunk"] == chunk]
        r0 = rows[0]
        if chunk >= 8:
            assert all(r0[k] == draws[chunk - 8][k] for k in ("delta_TP", "delta_c", "delta_d"))
        else:
            assert {abs(r0[k]) for k in ("delta_TP", "delta_c", "delta_d")} == {1.0}
        # engineering units (eq. 15, 18): the rig's own rates, damper plus the friction's viscous part
        assert r0["m_C"] == pytest.approx(85 + 40 * r0["delta_TP"], rel=1e-12)
        assert r0["c_C0"] == pytest.approx(P.spring.c * (1 + 0.4 * r0["delta_c"]), rel=1e-12)
        assert r0["d_C0"] == pytest.approx((P.damper.d + P.friction.d_visc) * (1 + 0.4 * r0["delta_d"]), rel=1e-12)
        tr = qcar.trim(P, r0["m_C"])
        pp = P.replace(**{"spring.c": r0["c_C0"], "damper.d": r0["d_C0"] - P.friction.d_visc,
                          "spring.free_length": tr.l_S0 + tr.F_S0 / r0["c_C0"]})
        assert qcar.trim(pp, r0["m_C"]).phi0 == pytest.approx(tr.phi0, abs=1e-9)  # the LFR's trim point
        ref = qcar.simulate_batch(pp, [r0["m_C"]], ["velocity:-5000", "passive"], roads, t_end=1.0, threads=2,
                                  progress=None).rows()
        assert len(ref) == len(rows)
        for a, b in zip(rows, ref):
            assert (a["controller"], a["road"]) == (b["controller"], b["road"])
            for k in ("rms_acc", "rms_z_C", "rms_travel", "rms_tyre", "max_abs_F_act", "t_end", "stable", "ended",
                      "reason", "verdict", "decay_rate", "cycle_amplitude", "cycle_force", "cycle_frequency"):
                assert a[k] == b[k], (chunk, k)  # bit for bit


def test_killed_worker_then_resume_runs_every_case_exactly_once(tmp_path):
    """A worker is SIGKILLed mid-campaign (Dask re-runs its chunks), then the campaign's own
    process is killed; --resume finishes it without touching the chunks already written."""
    from distributed import Client, LocalCluster

    toml = tmp_path / "kill.toml"
    toml.write_text('name = "kill"\ncontrollers = ["velocity:-5000"]\n[masses]\nrange = [45, 125]\n'
                    '[struts]\nparam_unc = 0.3\nsamples = 16\nseed = 3\ncorners = false\n'
                    '[roads]\nspecs = ["iso8608:C"]\nseeds = [1, 2, 3]\n[run]\nduration = 12.0\n')
    out = tmp_path / "res"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cl, Client(cl) as client:
        pids = client.run(os.getpid)
        cmd = [QCAR, "campaign", "run", str(toml), "--out", str(out), "--scheduler", cl.scheduler_address, "--quiet"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        chunks_dir = out / "chunks"
        _wait_for(lambda: len(list(chunks_dir.glob("chunk-*.parquet"))) >= 1, proc)
        os.kill(next(iter(pids.values())), signal.SIGKILL)   # a worker dies with a chunk in hand
        _wait_for(lambda: len(list(chunks_dir.glob("chunk-*.parquet"))) >= 4, proc)
        proc.send_signal(signal.SIGKILL)                      # and then the campaign itself
        proc.wait(timeout=30)
        before = {f.name: f.read_bytes() for f in chunks_dir.glob("chunk-*.parquet")}
        assert 4 <= len(before) < 16, "the campaign must be interrupted midway for this test"
        r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert f"ran {16 - len(before)} (found {len(before)} done)" in r.stdout
    after = {f.name: f.read_bytes() for f in chunks_dir.glob("chunk-*.parquet")}
    assert len(after) == 16 and all(after[n] == b for n, b in before.items())  # finished chunks untouched
    assert not list(chunks_dir.glob("*.tmp"))
    rows = campaign.read_results(out).to_pylist()
    assert sorted(r["case_id"] for r in rows) == list(range(48))
    assert len({(r["chunk"], r["road"]) for r in rows}) == 48


def _wait_for(cond, proc, timeout=120.0):
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"campaign ended early: {proc.returncode} {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.02)


def test_report_counts_the_certified_set(cluster_run, certs, lab, capsys):
    """The light certificate (velocity:-5000, 45..85 kg, strut +-40 %: real, signed, its proof
    re-checked) covers part of the campaign's cases; the verdict counts exactly those."""
    camp, out, _, _ = cluster_run
    cert = str(certs["light"])
    rows = campaign.read_results(out).to_pylist()
    inside = [r for r in rows if r["controller"] == "velocity:-5000" and 45 <= r["m_C"] <= 85
              and abs(r["c_C0"] / 32200 - 1) <= 0.4 + 1e-12 and abs(r["d_C0"] / 1050 - 1) <= 0.4 + 1e-12]
    assert 0 < len(inside) < len(rows) / 2
    trust = ["--trust", str(lab / "lab.pub")]
    assert main(["campaign", "report", str(out), "--certificate", cert, *trust, "--json"]) == 0
    v = json.loads(capsys.readouterr().out)
    assert v["inside"] == {"cases": len(inside), "stable": sum(r["stable"] for r in inside)}
    assert v["outside"]["cases"] == len(rows) - len(inside)
    assert v["certificate"]["mass_range"] == [45.0, 85.0] and v["certificate"]["param_unc"] == 0.4
    assert main(["campaign", "report", str(out), "--certificate", cert, *trust]) == 0
    text = capsys.readouterr().out
    assert f"verdict: {len(inside)} of {len(inside)} cases stable inside the certified set" in text
    assert "signature and proof verified" in text


def test_report_lists_every_run_of_a_friction_free_certificate_that_ends_in_a_limit_cycle(tmp_path, certs, lab,
                                                                                           capsys):
    """velocity:-14000 over 124..125 kg is proved robustly stable on the friction-free model (a real
    certificate, --friction off); on the nonlinear rig the strut's stick-slip friction puts both
    corners into a sustained limit cycle after a 5 cm bump, and the report names those cases."""
    toml = tmp_path / "c.toml"
    toml.write_text(f'certificate = "{certs["heavy"]}"\n[struts]\nsamples = 0\n[roads]\nspecs = ["bump:0.05:0.5"]\n'
                    '[run]\nduration = 2.0\n')
    trust = ["--trust", str(lab / "lab.pub")]
    assert main(["campaign", "run", str(toml), "--out", str(tmp_path / "res"), *trust, "--quiet"]) == 0
    capsys.readouterr()
    assert main(["campaign", "report", str(tmp_path / "res"), *trust]) == 0
    text = capsys.readouterr().out
    assert "verdict: 0 of 2 cases stable inside the certified set" in text  # corners: 124 kg and 125 kg
    unstable = [line for line in text.splitlines() if line.startswith("  UNSTABLE case")]
    assert len(unstable) == 2 and all("limit cycle: " in line for line in unstable), text
    assert unstable[0].startswith("  UNSTABLE case 0: velocity:-14000, m_C = 124.00 kg, c_C0 = 32200 N/m")


def test_nonlinear_limit_brackets_the_rig_by_direct_simulation():
    road = qcar.roads.parse_road_spec("bump:0.05:0.5", duration=3.0)
    r = nonlinear_limit(P, 45.0, road, 3.0, R_far=-20000.0, tol=200.0)
    assert r["R_unstable"] is not None and 0 < r["R_stable"] - r["R_unstable"] <= 200.0
    for R, stable in ((r["R_stable"], True), (r["R_unstable"], False), (r["R_stable"] / 2, True),
                      (r["R_unstable"] * 1.5, False)):
        sim = qcar.simulate(P, 45.0, road=road, controller=f"velocity:{R}", t_end=3.0)
        assert sim.stable == stable, R
    assert -8000 < r["R_stable"] < -6500   # the paper: 45 kg unstable for R <= -7000 (ours: ~ -7300)


@pytest.mark.parametrize("over, message", [
    ({"struts": {"samples": -1}}, "[struts] samples = -1: must be in [0, 100000]"),
    ({"struts": {"param_unc": 1.0}}, "[struts] param_unc = 1.0: must be in [0, 1)"),
    ({"masses": {"range": [125, 45]}}, "[masses] range = [125, 45]: need [lo, hi] in kg with lo < hi"),
    ({"masses": {"range": [30, 125]}}, "[masses]/[struts]: mass range 30:125 kg: need payload.m_min = 45"),
    ({"roads": {"specs": ["iso8608:Q"]}}, "[roads]: road spec 'iso8608:Q': the road class 'Q' must be one of A, B"),
    ({"run": {"duration": 0}}, "[run] duration = 0: must be in (0, 100000]"),
    ({"struts": {"colour": 1}}, "[struts] unknown key(s) ['colour']"),
    ({"controllers": ["velocity:x"]}, "controllers: controller 'velocity:x'"),
])
def test_bad_campaign_is_one_line_exit_2_nothing_written(tmp_path, capsys, over, message):
    import tomli_w

    data = {"controllers": ["passive"], "masses": {"range": [45, 125]}}
    for k, v in over.items():
        data[k] = {**data.get(k, {}), **v} if isinstance(v, dict) else v
    toml = tmp_path / "bad.toml"
    toml.write_text(tomli_w.dumps(data))
    assert main(["campaign", "run", str(toml), "--out", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qcar campaign: error: ") and message in err and "\n" not in err
    assert not (tmp_path / "res").exists()


def test_certificate_fixes_the_uncertainty_and_resume_checks_the_campaign(tmp_path, certs, lab, capsys):
    cert = certs["light"]
    trust = ["--trust", str(lab / "lab.pub")]
    (tmp_path / "a.toml").write_text(f'certificate = "{cert}"\n[struts]\nparam_unc = 0.4\n')
    assert main(["campaign", "run", str(tmp_path / "a.toml"), "--out", str(tmp_path / "r"), *trust]) == 2
    assert "param_unc: given by the certificate" in capsys.readouterr().err
    keys = [lab / "lab.pub"]
    camp = campaign.load(_write(tmp_path / "b.toml", f'certificate = "{cert}"\n[struts]\nsamples = 2\n'), trust=keys)
    assert (camp.controllers, camp.mass_range, camp.param_unc) == (("velocity:-5000",), (45.0, 85.0), 0.4)
    other = campaign.load(_write(tmp_path / "c.toml", "[struts]\nsamples = 2\n"), certificate=cert, trust=keys)
    assert dataclasses.replace(other, name=camp.name) == camp  # --certificate: as if the file named it
    ms = [c.m_C for c in campaign.chunks(camp)]
    assert len(ms) == 10 and min(ms) == 45.0 and max(ms) == 85.0
    assert main(["campaign", "run", str(tmp_path / "b.toml"), "--out", str(tmp_path / "r"), *trust, "--quiet"]) == 0
    _write(tmp_path / "b.toml", f'certificate = "{cert}"\n[struts]\nsamples = 3\n')
    assert main(["campaign", "run", str(tmp_path / "b.toml"), "--out", str(tmp_path / "r"), *trust, "--resume"]) == 2
    assert "holds results of a different campaign" in capsys.readouterr().err


def _write(path, text):
    path.write_text(text)
    return path


def test_mu_split_over_workers_gives_the_conjunction_of_the_sub_ranges(capsys):
    """qcar mu --scheduler local --split 2, R = -7000 over 45..125 kg (mu 1.18, not robustly
    stable, worst mass ~51 kg: docs/uncertain-model.md section 5): the lower half is not robustly
    stable and holds the worst mass, the upper half is (there even -10000 is, same section), and
    the verdict over the range is their conjunction."""
    assert main(["mu", "--gain", "-7000", "--mass", "45:125", "--freqs", "20", "--scheduler", "local", "--split",
                 "2", "--json"]) == 0
    [out] = json.loads(capsys.readouterr().out)
    lower, upper = out["sub_ranges"]
    assert (lower["mass_range"], upper["mass_range"]) == ([45, 85], [85, 125])
    assert lower["robustly_stable"] is False and lower["mu_upper_peak"] > 1
    assert upper["robustly_stable"] is True and upper["mu_upper_peak"] < 1
    assert out["robustly_stable"] is False and out["mu_upper_peak"] == lower["mu_upper_peak"]
    assert 45 <= out["worst"]["m_C"] <= 60

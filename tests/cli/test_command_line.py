"""The qcar command line: output, JSON, exit codes, bad input writes nothing."""
import json
import re
import subprocess
import sys

import pytest

from helpers import run_qcar as run
from qcar.cli import main


def test_trim_table_and_json(capsys):
    code, out, _ = run(capsys, "trim", "--mass", "45:125:40")
    assert code == 0
    assert "75.000" in out and "1147.3" in out and "98.117" in out
    code, out, _ = run(capsys, "trim", "--mass", "45,85", "--json")
    rows = json.loads(out)
    assert [r["m_C"] for r in rows] == [45.0, 85.0]
    assert rows[0]["phi0_deg"] == pytest.approx(75.0)


def test_simulate_single_run_writes_signals_and_table(capsys, tmp_path):
    sig, table = tmp_path / "sig.csv", tmp_path / "table.csv"
    code, out, _ = run(capsys, "simulate", "--mass", "45", "--controller", "velocity:-3000", "--road", "bump:0.03:0.5",
                       "--duration", "1", "--signals", str(sig), "--out", str(table), "--json")
    assert code == 0
    row = json.loads(out)[0]
    assert row["ended"] == "completed" and row["stable"] is True
    assert float(row["rms_acc"]) > 0
    header = sig.read_text().splitlines()[0].split(",")
    assert "z_C" in header and "F_act" in header
    assert len(sig.read_text().splitlines()) == 1002  # header + t = 0 .. 1 s at 1 ms
    assert table.exists()


def test_simulate_batch_reports_instability(capsys, tmp_path):
    out_csv = tmp_path / "batch.csv"
    code, out, err = run(capsys, "simulate", "--mass", "45,85", "--controller", "velocity:-12000", "--road",
                         "bump:0.01:0.5", "--duration", "2", "--out", str(out_csv))
    assert code == 0
    # 45 kg takes 7215 N s/m, 85 kg 12624: both ride the actuator's limits in a limit cycle
    assert "45 kg velocity:-12000 bump: limit cycle: " in out and "85 kg velocity:-12000 bump: limit cycle: " in out
    assert err == ""  # the progress bar is quiet when stderr is not a terminal (tests/test_new_user.py: on a tty)
    lines = out_csv.read_text().splitlines()
    assert len(lines) == 3 and "stable" in lines[0]


@pytest.mark.parametrize("argv, message", [
    (["trim", "--mass", "-5"], "masses must be positive"),
    (["trim", "--mass", "45:125:0"], "need lo <= hi and a step > 0"),
    (["trim", "--mass", "400"], "cannot hold m_C = 400 kg"),
    (["simulate", "--controller", "velocity:fast"], "the gain 'fast' is not a number"),
    (["simulate", "--road", "gravel"], "gravel"),
    (["simulate", "--rig", "/nonexistent/rig.toml"], "no such parameter file"),
    (["simulate", "--dt", "0.01"], "must be in [1e-07, Ts"),
    (["simulate", "--mass", "45,85", "--plot", "x.png"], "--plot needs a single run"),
])
def test_bad_input_exits_2_with_a_clear_message(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert message in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_unknown_option_is_an_argparse_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "qcar.cli", "simulate", "--mas", "45"], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "unrecognized arguments" in proc.stderr or "ambiguous" in proc.stderr or "--mas" in proc.stderr


def test_demo_writes_figures(capsys, tmp_path):
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path / "out"), "--duration", "2", "--skip-mu")
    assert code == 0
    assert "iso8608:C  passive" in out and "bump       R = -3000" in out
    assert (tmp_path / "out" / "fig8_iso8608_C.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "fig8_bump.png").stat().st_size > 10_000


def test_demo_runs_the_whole_flow(capsys, tmp_path):
    """Simulation -> mu certificate -> HIL through the gate, with complete logs."""
    out = tmp_path / "out"
    # --skip-synth: the synthesis half (100+ s) runs in tools/check-wheel.sh and in
    # tests/cli/test_demo_synthesis.py (pytest -m slow)
    code, text, _ = run(capsys, "demo", "--out", str(out), "--duration", "2", "--skip-synth")
    assert code == 0
    assert "robustly stable; wrote" in text
    # every step prints its wall time, as the README says
    steps = [line for line in text.splitlines() if line.startswith(("simulations:", "mu analysis", "HIL ("))]
    assert len(steps) == 3 and all(re.search(r"[ (]\d+\.\d s\)$", line) for line in steps), steps
    cert = json.loads((out / "certificate.json").read_text())
    result = cert["claims"]["result"]  # a signed certificate (qcar.certificate)
    assert result["robustly_stable"] and result["mu_upper_peak"] < 1
    assert cert["claims"]["uncertainty"]["friction"] == "strut-damping-df-disc"   # what the default gate requires
    summary = json.loads((out / "hil" / "summary.json").read_text())
    assert summary["ended"] == "completed" and summary["gate"]["checked"]
    assert (out / "hil" / "bus.log").stat().st_size > 10_000


def test_hil_without_its_runtime_says_why(monkeypatch, capsys):
    """Without python-can/cantools the hil verb still parses and says what is missing (exit 1)."""
    import sys

    monkeypatch.setitem(sys.modules, "qcar.hil", None)     # makes `from qcar.hil import cli` fail
    monkeypatch.delitem(sys.modules, "qcar.cli.hil", raising=False)
    assert main(["hil", "--controller", "passive", "--mass", "60"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("qcar hil: unavailable (") and "qcar.hil" in err

"""A co-simulation FMU as a controller (through FMPy): the velocity law exported as an FMU runs in
qcar compare, simulate and the HIL run exactly as the built-in velocity:R, and the gate calls it
uncertified."""
from __future__ import annotations

import ctypes
import json
import os
import time
import zipfile

import numpy as np
import pytest

pytest.importorskip("fmpy")

import qcar  # noqa: E402
from qcar.cli.main import main  # noqa: E402
from qcar.compare import compare  # noqa: E402
from qcar.plant import fmu  # noqa: E402
from qcar.plant.controllers import ControllerError, FmuController, load_controller, parse_controller_spec  # noqa: E402

R = -3000.0


@pytest.fixture(scope="module")
def vel_fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("ctrl") / "velocity.fmu"
    fmu.export_velocity(R, path, Ts=1e-3)
    return path


def test_fmu_controller_in_compare_equals_the_built_in_one(vel_fmu):
    """One multiplication either way (R * z_C_dot measured): the runs agree to the bit."""
    p = qcar.Params.testrig()
    c = compare(p, [str(vel_fmu), f"velocity:{R:g}"], masses=[45.0, 125.0], roads=["iso8608:C", "bump:0.05:0.5"],
                seeds=[1], duration=1.0)
    by = {(r["controller"], r["m_C"], r["road"]): r for r in c.runs}
    for m in (45.0, 125.0):
        for road in ("iso8608:C", "bump:0.05:0.5"):
            got, ref = by[(str(vel_fmu), m, road)], by[(f"velocity:{R:g}", m, road)]
            assert ref["max_abs_F_act"] > 100.0           # the controller acts
            for key in ("rms_acc", "rms_travel", "rms_tyre", "max_abs_F_act", "max_abs_F_cmd", "stable"):
                assert got[key] == ref[key], (m, road, key)
            a, b = c.signals[(str(vel_fmu), m, road)], c.signals[(f"velocity:{R:g}", m, road)]
            np.testing.assert_array_equal(a["z_C"], b["z_C"])
            np.testing.assert_array_equal(a["F_cmd"], b["F_cmd"])


def test_runs_started_together_leave_the_working_directory_where_it_was(vel_fmu, monkeypatch):
    """FMPy loads an FMU's library from inside its binaries folder and changes back; the batch's
    two threads (four cases each) each make an instance per run. A load that takes 20 ms (a slow
    disk) makes their loads overlap every time; without loading one at a time the process is left
    in the binaries folder and every relative path after it breaks."""
    import fmpy.fmi1

    class SlowDisk:
        def LoadLibrary(self, name):
            time.sleep(0.02)                      # releases the GIL, as dlopen does
            return ctypes.cdll.LoadLibrary(name)

    monkeypatch.setattr(fmpy.fmi1, "cdll", SlowDisk())
    start = os.getcwd()
    monkeypatch.chdir(start)                      # restored after the test even when it fails
    road = qcar.roads.parse_road_spec("iso8608:C", 0.1)
    out = qcar.simulate_batch(qcar.Params.testrig(), [45.0] * 8, [str(vel_fmu)], [road], t_end=0.05, threads=2)
    assert len(out) == 8 and np.all(out["stable"])
    assert os.getcwd() == start


def test_a_library_that_does_not_load_is_an_error_naming_the_fmu_and_the_directory_stays(vel_fmu, tmp_path,
                                                                                          monkeypatch):
    """An FMU whose binary does not load (built for a newer C library, or damaged): FMPy raises
    a bare Exception from inside the binaries folder it changed to; qcar names the file and the
    process stays where it was."""
    from qcar.plant.fmu_controller import FmuControllerError, FmuModel

    bad = tmp_path / "damaged.fmu"
    with zipfile.ZipFile(vel_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, b"\x7fELF not a library" if item.filename.endswith(".so") else data)
    start = os.getcwd()
    monkeypatch.chdir(start)
    with pytest.raises(FmuControllerError, match=r"damaged\.fmu: its linux64 library does not load"):
        FmuModel(bad).runtime(1e-3)
    assert os.getcwd() == start
    road = qcar.roads.parse_road_spec("iso8608:C", 0.1)
    with pytest.raises(FmuControllerError, match="does not load"):
        qcar.simulate_batch(qcar.Params.testrig(), [45.0], [str(bad)], [road], t_end=0.05)
    assert os.getcwd() == start

def test_a_different_gain_is_seen(tmp_path, vel_fmu):
    """The comparison can fail: an FMU with another gain gives another run."""
    other = fmu.export_velocity(-2000.0, tmp_path / "v2.fmu")
    p = qcar.Params.testrig()
    a = qcar.simulate(p, 45.0, qcar.roads.parse_road_spec("bump:0.05:0.5", 1.0), str(other), t_end=1.0, settle=0.0)
    b = qcar.simulate(p, 45.0, qcar.roads.parse_road_spec("bump:0.05:0.5", 1.0), f"velocity:{R:g}", t_end=1.0,
                      settle=0.0)
    assert np.max(np.abs(a["z_C"] - b["z_C"])) > 1e-4


def test_cli_compare_and_simulate_take_an_fmu(vel_fmu, capsys):
    argv = ["compare", "--controller", str(vel_fmu), "--controller", f"velocity:{R:g}", "--mass", "45",
            "--road", "bump:0.05:0.5", "--seeds", "1", "--duration", "1.0", "--json"]
    assert main(argv) == 0
    rows = {r["controller"]: r for r in json.loads(capsys.readouterr().out)["table"]}
    assert rows[str(vel_fmu)]["rms_acc"] == rows[f"velocity:{R:g}"]["rms_acc"]
    assert main(["simulate", "--controller", str(vel_fmu), "--mass", "45", "--road", "bump:0.05:0.5",
                 "--duration", "1.0", "--json"]) == 0
    out = capsys.readouterr().out
    assert str(vel_fmu) in out


def test_hil_runs_it_without_the_gate_and_the_gate_refuses_it(vel_fmu, tmp_path, capsys):
    log = tmp_path / "hil"
    code = main(["hil", "--controller", str(vel_fmu), "--no-gate", "--log-dir", str(log), "--duration", "0.2",
                 "--quiet"])
    assert code == 0
    assert "is an FMU controller: uncertified" in capsys.readouterr().err
    summary = json.loads((log / "summary.json").read_text())
    assert "uncertified" in summary["gate"]["note"]
    cert = tmp_path / "none.json"
    cert.write_text("{}")
    assert main(["hil", "--controller", str(vel_fmu), "--certificate", str(cert), "--log-dir",
                 str(tmp_path / "gated"), "--duration", "0.2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "an FMU controller is uncertified" in err and not (tmp_path / "gated").exists()


def test_a_controller_fmu_must_name_sensors_and_f_cmd(tmp_path, vel_fmu):
    # the rig FMU is no controller: inputs z_R, z_R_dot, F_cmd
    rig = fmu.export_rig(qcar.Params.testrig(), tmp_path / "rig.fmu")
    with pytest.raises(ControllerError, match=r"inputs \['F_cmd', 'z_R', 'z_R_dot'\] are not sensors"):
        parse_controller_spec(str(rig))
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ControllerError, match="not a valid FMU"):
        parse_controller_spec(str(bad))
    with pytest.raises(ControllerError, match="sample time"):
        FmuController(vel_fmu).runtime(2e-3)
    with pytest.raises(ControllerError, match="no linear model"):
        load_controller(str(vel_fmu))
    assert "resources/params.txt" not in zipfile.ZipFile(vel_fmu).namelist()

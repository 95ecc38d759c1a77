"""The drive checks a certified state-space controller by running it itself (qcar.hil.shadow): a
controller node that announces the certified digest and runs another law is faulted on its first
command the certified controller would not have sent; the certified one, with lost sensor frames
or across two processes, is never faulted."""
import json
import subprocess
import sys
import textwrap

import can
import numpy as np
import pytest

import qcar
from helpers import read_csv
from qcar.cli import main
from qcar.hil.drive import State, state_of_statusword
from qcar.hil.gate import GateDecision
from qcar.hil.protocol import Protocol
from qcar.hil.shadow import ShadowLaw

PROTO = Protocol()
SS = "rig/controllers/example_ss.toml"
CERTIFIED = qcar.controllers.parse_controller_spec(SS)


def frames(log_dir):
    return [PROTO.decode(msg) for msg in can.LogReader(str(log_dir / "bus.log"))]


def _rogue_file(tmp_path, C="-6000.0"):
    text = open(SS).read()
    assert "C = [[-3000.0]]" in text
    path = tmp_path / "rogue.toml"
    path.write_text(text.replace("C = [[-3000.0]]", f"C = [[{C}]]"))
    return path


def _gate(announce=b"\x07" * 8, law=CERTIFIED):
    return GateDecision(True, False, "cert.json", "certified (test)", announce=announce, law_controller=law)


def assert_only_certified_commands_acted(plant_dir):
    """Every set-point the enabled drive applied is the certified controller's output (its C++
    runtime, replayed on the readings in signals_plant.csv) for the reading before it."""
    rows = read_csv(plant_dir / "signals_plant.csv")
    rt = CERTIFIED.runtime(1e-3)
    u = [rt.update((a, p, v)) for a, p, v in zip(rows["y_acc"], rows["y_phi"], rows["y_vel"])]
    enabled = [state_of_statusword(int(w)) is State.OPERATION_ENABLED for w in rows["statusword"]]
    checked = 0
    for k in range(1, len(u)):
        if enabled[k] and rows["F_set"][k] != 0.0:
            assert rows["F_set"][k] == PROTO.quantise_force(u[k - 1]), k
            checked += 1
    return rows, checked


def test_the_shadow_explains_the_certified_controller_and_nothing_else():
    """Unit: the certified outputs pass; one off by 2 mN, or of another gain, does not."""
    shadow = ShadowLaw(CERTIFIED, 1e-3, 2500.0)
    rt, rng = CERTIFIED.runtime(1e-3), np.random.default_rng(3)
    for _ in range(200):
        y = (0.0, 1.3, float(rng.normal(0, 0.05)))
        shadow.reading(*y)
        u = PROTO.quantise_force(rt.update(y))
        assert shadow.explain(u + 2e-3) is None or u == 0.0
        explained = shadow.explain(u)
        assert explained is not None
        shadow.accept(explained)
    assert len(shadow.hypotheses) <= 4


def test_a_command_lost_on_the_bus_is_explained_by_the_reading_the_controller_consumed():
    """The alive counter steps by 2 over a lost command: its reading may have moved the
    controller's state, and the next command is explained only with that step."""
    shadow, rt = ShadowLaw(CERTIFIED, 1e-3, 2500.0), CERTIFIED.runtime(1e-3)
    for i in range(12):
        y = (0.0, 1.3, 0.01 * (i + 1))
        shadow.reading(*y)
        u = PROTO.quantise_force(rt.update(y))
        if i == 5:
            continue                                  # this command never reaches the drive
        if i == 6:
            assert shadow.explain(u) is None          # as if nothing were lost: not the law
        explained = shadow.explain(u, lost=1 if i == 6 else 0)
        assert explained is not None, i
        shadow.accept(explained)


def test_a_certified_controller_with_lost_sensor_frames_is_never_faulted_by_the_shadow(make_session):
    """The controller sends the safe 0 N on a lost frame and keeps its state: the shadow keeps the
    states it can be in, and every command it took is still the certified law's."""
    session = make_session(controller=CERTIFIED, gate=_gate(), duration=1.0,
                           drop_sensor=lambda k: k % 7 == 3 or 200 <= k < 203)
    summary = session.run()
    assert summary["ended"] == "completed", summary["faults"]
    assert summary["fault_counts"]["commands_rejected"]["law"] == 0
    assert summary["controller"]["sensors"]["lost"] > 100


def test_a_controller_node_announcing_the_certified_digest_with_another_law_is_faulted_in_process(
        make_session, tmp_path):
    rogue = qcar.controllers.parse_controller_spec(str(_rogue_file(tmp_path)))
    session = make_session(controller=rogue, gate=_gate(), duration=1.0)
    summary = session.run()
    assert summary["ended"] == "fault"
    assert ("law", "drive") in {(f["kind"], f["node"]) for f in summary["faults"]}
    assert summary["fault_counts"]["commands_rejected"]["law"] >= 1
    assert_only_certified_commands_acted(session.log_dir)


# ---------------------------------------------------------------- two processes

_ROGUE_CONTROLLER = textwrap.dedent("""
    import sys
    import qcar
    from qcar.hil.gate import GateDecision
    from qcar.hil.session import Session
    bus, ctrl, digest, log = sys.argv[1:]
    road = qcar.roads.parse_road_spec("iso8608:C", duration=1.5, seed=1)
    gate = GateDecision(True, False, "cert.json", "announces the certified digest",
                        announce=bytes.fromhex(digest))
    summary = Session(params=qcar.Params.testrig(), mass=45.0, road=road, duration=0.5, bus=bus,
                      node="controller", log_dir=log, gate=gate,
                      controller=qcar.controllers.parse_controller_spec(ctrl)).run()
    print(summary["ended"])
""")


@pytest.fixture(scope="module")
def ss_cert(tmp_path_factory):
    d = tmp_path_factory.mktemp("shadow-keys")
    assert main(["keygen", "--out", str(d / "lab")]) == 0
    # These tests are about the shadow, not the friction: the example (R = -3000 through a 50 Hz
    # low-pass) is not certified over 45-125 kg by the friction screening's error disc (its upper
    # bound reaches 1 at the end of the damping map), so it is certified friction-free, at a rig
    # whose gate file takes that (the default gate requires the screening).
    qcar.Params.testrig().save(d / "rig.toml")
    (d / "rig.gate.toml").write_text('weaker_than_defaults = true\n[minimum]\nfriction = "none"\n')
    assert main(["certify", "--controller", SS, "--freqs", "20", "--friction", "off", "--rig", str(d / "rig.toml"),
                 "--key", str(d / "lab.key"), "--out", str(d / "ss.json")]) == 0
    return d


def _split(tmp_path, ss_cert, controller_cmd):
    from qcar.hil.bus import RemoteServer
    common = ["--controller", SS, "--mass", "45", "--road", "iso8608:C", "--duration", "0.5", "--quiet",
              "--certificate", str(ss_cert / "ss.json"), "--trust", str(ss_cert / "lab.pub"),
              "--rig", str(ss_cert / "rig.toml")]
    with RemoteServer() as server:
        plant = subprocess.Popen([sys.executable, "-m", "qcar.hil", "--node", "plant", "--bus", server.spec,
                                  "--log-dir", str(tmp_path / "plant"), *common],
                                 stderr=subprocess.PIPE, text=True)
        ctrl = subprocess.run(controller_cmd(server.spec, common), capture_output=True, text=True, timeout=300)
        _, plant_err = plant.communicate(timeout=120)
    return plant.returncode, plant_err, ctrl


def test_split_run_an_uncertified_controller_announcing_the_certified_digest_is_faulted(tmp_path, ss_cert):
    from qcar.certificate import claims_digest
    claims = json.loads((ss_cert / "ss.json").read_text())["claims"]
    digest = claims_digest(claims)[:8].hex()
    rogue = _rogue_file(tmp_path)

    def rogue_process(bus, common):
        return [sys.executable, "-c", _ROGUE_CONTROLLER, bus, str(rogue), digest, str(tmp_path / "ctrl")]

    code, err, ctrl = _split(tmp_path, ss_cert, rogue_process)
    assert code == 3, err                                   # the plant process ended in a fault
    assert ctrl.stdout.strip() == "fault", ctrl.stderr
    summary = json.loads((tmp_path / "plant" / "summary_plant.json").read_text())
    assert summary["plant"]["gate"]["announced_digest"] == digest    # the announcement was right
    assert [f["kind"] for f in summary["faults"] if f["node"] == "drive"][0] == "law"
    assert summary["plant"]["commands"]["rejected"]["law"] >= 1
    assert summary["plant"]["drive_state"] == "FAULT" and summary["plant"]["force_setpoint_N"] == 0.0
    # bus.log (the controller's log is the whole bus): the drive's EMCY 0xFF09, its last status
    # FAULT at zero force, and no force the certified law did not give.
    log = frames(tmp_path / "ctrl")
    assert any(name == "EMCY_Drive" and v["ErrorCode"] == 0xFF09 for name, v in log)
    statuses = [v for name, v in log if name == "Drive_TPDO1"]
    assert state_of_statusword(statuses[-1]["Statusword"]) is State.FAULT
    assert abs(statuses[-1]["ActualForce"]) <= 1.0
    assert_only_certified_commands_acted(tmp_path / "plant")


def test_split_run_of_the_certified_controller_on_both_sides_completes_with_the_shadow_on(tmp_path, ss_cert):
    def certified_process(bus, common):
        return [sys.executable, "-m", "qcar.hil", "--node", "controller", "--bus", bus,
                "--log-dir", str(tmp_path / "ctrl"), *common]

    code, err, ctrl = _split(tmp_path, ss_cert, certified_process)
    assert code == 0 and ctrl.returncode == 0, (err, ctrl.stderr)
    summary = json.loads((tmp_path / "plant" / "summary_plant.json").read_text())
    assert summary["ended"] == "completed" and summary["plant"]["commands"]["rejected"]["law"] == 0
    rows, checked = assert_only_certified_commands_acted(tmp_path / "plant")
    assert checked > 400                                     # the law acted, and was checked

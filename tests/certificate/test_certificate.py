"""The μ gate, attacked: qcar certify signs a certificate; qcar hil enables the drive only with one
signed by a trusted key that covers the run exactly and whose proof re-verifies. Every refusal is
exit 2, one line naming the reason, and no log directory."""
import copy
import csv
import hashlib
import json
import math
import os
import threading

import pytest

import qcar
from qcar import certificate
from qcar.certificate import proof as certificate_proof
from qcar.certificate.claims import proof_shapes
from qcar.cli import main


@pytest.fixture(scope="module")
def cert_path(keys):
    path = keys / "cert.json"
    code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--key",
                 str(keys / "lab.key"), "--out", str(path)])
    assert code == 0
    return path


SS = "rig/controllers/example_ss.toml"


@pytest.fixture(scope="module")
def ss_cert(keys, ff_rig):
    """One certificate of the example state-space controller for the module (the gate's
    re-verification re-runs its analysis once per process). Friction-free: the example (R = -3000
    behind a 50 Hz low-pass) is not certified over 45-125 kg by the friction screening's error disc
    (its upper bound reaches 1 at the end of the damping map); these tests are about the binding
    and the proof of a state-space certificate, so they run at a rig whose gate takes a
    friction-free proof (``ff_rig``: every run passes ``--rig`` of it, :func:`ss_gated`)."""
    path = keys / "ss-cert.json"
    assert main(["certify", "--controller", SS, "--freqs", "20", "--friction", "off", "--rig", str(ff_rig),
                 "--key", str(keys / "lab.key"), "--out", str(path)]) == 0
    return path


def ss_file(tmp_path, name, old, new):
    """A copy of the example controller with the text ``old`` replaced by ``new``."""
    text = open(SS).read()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def hil(tmp_path, controller, mass, *extra):
    log = tmp_path / "log"
    code = main(["hil", "--controller", controller, "--mass", mass, "--duration", "0.2",
                 "--log-dir", str(log), "--quiet", *extra])
    return code, log


def gated(keys, cert, *extra):
    return ["--certificate", str(cert), "--trust", str(keys / "lab.pub"), *extra]


def ss_gated(keys, cert, *extra):
    """:func:`gated` at the rig of ``ff_rig`` (a gate that takes friction-free proofs)."""
    return gated(keys, cert, "--rig", str(keys / "ff.toml"), *extra)


def refused(capsys, tmp_path, keys, cert, says, controller="velocity:-3000", mass="60", extra=(), ff=False):
    """qcar hil refuses ``cert`` saying ``says`` (``ff``: at the rig of ``ff_rig``)."""
    code, log = hil(tmp_path, controller, mass, *(ss_gated if ff else gated)(keys, cert, *extra))
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("qcar hil: error: ") and says in err, err
    assert len(err.strip().splitlines()) == 1
    assert not log.exists()                       # nothing written, the drive never enabled


def forge(tmp_path, cert_path, keys, edit, resign=None):
    """A copy of the certificate with ``edit(cert)`` applied, re-signed with ``resign``."""
    cert = json.loads(cert_path.read_text())
    edit(cert)
    if resign is not None:
        cert = certificate.sign(cert["claims"], certificate.load_private_key(keys / resign))
    path = tmp_path / f"forged{len(list(tmp_path.iterdir()))}.json"
    path.write_text(json.dumps(cert))
    return path


def test_keygen_writes_a_private_key_only_its_owner_reads_and_never_overwrites(keys, capsys):
    assert os.stat(keys / "lab.key").st_mode & 0o777 == 0o600
    assert b"PUBLIC KEY" in (keys / "lab.pub").read_bytes()
    assert main(["keygen", "--out", str(keys / "lab")]) == 2
    assert "never overwritten" in capsys.readouterr().err


def test_certificate_binds_what_the_analysis_assumed(cert_path, rig):
    cert = json.loads(cert_path.read_text())
    c = cert["claims"]
    assert cert["format"] == certificate.FORMAT and cert["signature"]["alg"] == "ed25519"
    assert c["controller"] == {"kind": "velocity", "gain": -3000.0, "spec": "velocity:-3000.0"}
    assert c["loop"] == {"Ts": 1e-3, **certificate.LOOP_DELAY}
    assert c["uncertainty"]["mass_range"] == [45.0, 125.0]
    assert c["safety"] == {"watchdog_cycles": 5, "sensor_loss_cycles": 5,
                           "ramp_rate_N_per_s": rig.actuator.rate_max}
    assert c["result"]["robustly_stable"] is True and c["result"]["mu_upper_peak"] < 1
    assert c["rig"]["params_sha256"] == certificate.rig_digest(rig)


def test_certified_run_goes_on_the_loop_and_the_summary_says_what_was_verified(cert_path, keys,
                                                                               tmp_path):
    code, log = hil(tmp_path, "velocity:-3000", "60", *gated(keys, cert_path))
    assert code == 0
    summary = json.loads((log / "summary.json").read_text())
    gate = summary["gate"]
    assert gate["checked"] and not gate["no_gate"] and "certified" in gate["note"]
    assert any("re-verified" in line and "no optimisation" in line for line in gate["verified"])
    assert any("Ed25519" in line for line in gate["verified"])
    # The controller announced the digest, the drive required it and saw it.
    assert summary["plant"]["gate"]["announced_digest"] == gate["announce"]
    assert summary["plant"]["gate"]["required_digest"] == gate["announce"]


# Issue 12 item 1: an edited certificate with its digest recomputed passes no more -- there is no
# digest to recompute, and a signature cannot be made without the private key.
@pytest.mark.parametrize("edit", [
    lambda c: c["claims"]["controller"].update(gain=50000.0),
    lambda c: c["claims"]["result"].update(mu_upper_peak=0.01),
    lambda c: c["claims"]["uncertainty"].update(mass_range=[1e-3, 1e5]),
    lambda c: c["claims"].update(created="2030-01-01T00:00:00+00:00"),
])
def test_an_edited_certificate_fails_the_signature(cert_path, keys, tmp_path, capsys, edit):
    refused(capsys, tmp_path, keys, forge(tmp_path, cert_path, keys, edit), "is not valid for any "
            "trusted key")


def test_a_certificate_signed_by_an_untrusted_key_is_refused(cert_path, keys, tmp_path, capsys):
    forged = forge(tmp_path, cert_path, keys,
                   lambda c: c["claims"]["controller"].update(gain=-20000.0), resign="other.key")
    refused(capsys, tmp_path, keys, forged, "not valid for any trusted key",
            controller="velocity:-20000")


def test_without_a_trusted_key_nothing_is_accepted(cert_path, tmp_path, capsys):
    code, log = hil(tmp_path, "velocity:-3000", "60", "--certificate", str(cert_path))
    assert code == 2 and "no trusted key" in capsys.readouterr().err and not log.exists()


# Item 1 and 5: type confusion, a recomputed "false" string, sizes -- refused by the schema.
@pytest.mark.parametrize("edit, says", [
    (lambda c: c["claims"]["result"].update(robustly_stable="false"), "must be true or false"),
    (lambda c: c["claims"]["uncertainty"].update(mass_range=[45, 85, 125]), "must be [lo, hi]"),
    (lambda c: c["claims"]["uncertainty"].update(mass_range=["45", "125"]), "finite number"),
    (lambda c: c["claims"]["controller"].update(gain="-3000"), "claims.controller.gain"),
    (lambda c: c["claims"]["loop"].update(Ts=True), "claims.loop.Ts"),
    (lambda c: c["claims"].update(extra=1), "must have exactly the entries"),
    (lambda c: c["claims"]["rig"].update(source="x" * 10000), "at most 256 characters"),
    (lambda c: c.update(format="qcar-mu-certificate/1"), "this qcar reads"),
])
def test_schema_violations_are_refused_even_when_signed_by_a_trusted_key(cert_path, keys,
                                                                         tmp_path, capsys, edit,
                                                                         says):
    resign = "lab.key" if says != "this qcar reads" else None
    try:
        forged = forge(tmp_path, cert_path, keys, edit, resign=resign)
    except (TypeError, ValueError):              # not even signable: the same refusal by load
        forged = forge(tmp_path, cert_path, keys, edit)
    refused(capsys, tmp_path, keys, forged, says)


# Item 2, 3, 5: coverage -- everything the stability depends on must be what was certified.
@pytest.mark.parametrize("controller, mass, extra, says", [
    ("velocity:-3000.0049999", "60", [], "certifies controller velocity:-3000.0 exactly"),
    ("velocity:-5000", "60", [], "certifies controller velocity:-3000.0 exactly"),
    ("rig/controllers/example_ss.toml", "60", [], "certifies controller velocity:-3000.0"),
    ("velocity:-3000", "130", [], "certifies m_C in [45, 125] kg; --mass 130 kg is outside"),
    ("velocity:-3000", "60", ["--Ts", "0.02"], "certifies Ts = 0.001 s, the run has --Ts 0.02"),
    ("velocity:-3000", "60", ["--watchdog-cycles", "50"], "certifies the safety options"),
    ("velocity:-3000", "60", ["--ramp-rate", "1e4"], "certifies the safety options"),
])
def test_a_run_the_certificate_does_not_cover_is_refused(cert_path, keys, tmp_path, capsys,
                                                         controller, mass, extra, says):
    refused(capsys, tmp_path, keys, cert_path, says, controller=controller, mass=mass,
            extra=extra)


def test_another_rig_is_refused_and_the_same_parameters_reformatted_are_not(cert_path, keys,
                                                                            tmp_path, capsys,
                                                                            rig):
    other = tmp_path / "stiffer.toml"
    rig.replace(**{"spring.c": 36000.0}).save(other)
    refused(capsys, tmp_path, keys, cert_path, "certifies a different rig", extra=["--rig", str(other)])
    same = tmp_path / "same.toml"
    rig.save(same, header="re-saved copy")
    code, _ = hil(tmp_path / "b", "velocity:-3000", "60", *gated(keys, cert_path, "--rig", str(same)))
    assert code == 0


def test_less_uncertainty_than_the_rig_requires_is_refused(keys, tmp_path, capsys, rig):
    """Item 3: velocity:-7000 with --input-unc 0 gives μ < 1, proving nothing about the rig."""
    claims = json.loads((keys / "cert.json").read_text())["claims"]
    claims = copy.deepcopy(claims)
    claims["controller"].update(gain=-7000.0, spec="velocity:-7000.0")
    claims["uncertainty"]["input_unc"] = 0.0
    claims["result"]["mu_upper_peak"] = 0.457
    path = tmp_path / "weak.json"
    certificate.save(certificate.sign(claims, certificate.load_private_key(keys / "lab.key")), path)
    refused(capsys, tmp_path, keys, path, "is less than the rig requires",
            controller="velocity:-7000")
    # A gate file next to the rig file can require more (here: 10 % spring/damper uncertainty).
    rig_file = tmp_path / "lab.toml"
    rig.save(rig_file)
    (tmp_path / "lab.gate.toml").write_text(
        f'trusted_keys = ["{keys / "lab.pub"}"]\n[minimum]\nparam_unc = 0.1\n')
    code, log = hil(tmp_path, "velocity:-3000", "60", "--certificate", str(keys / "cert.json"),
                    "--rig", str(rig_file))
    err = capsys.readouterr().err
    assert code == 2 and "param_unc >= 0.1" in err and "lab.gate.toml" in err


def test_a_signed_claim_the_analysis_does_not_reproduce_is_refused(cert_path, keys, tmp_path,
                                                                   capsys):
    """A certificate is evidence, not a ticket: a trusted signer's optimistic μ is re-checked."""
    forged = forge(tmp_path, cert_path, keys,
                   lambda c: c["claims"]["result"].update(mu_upper_peak=0.1), resign="lab.key")
    refused(capsys, tmp_path, keys, forged, "above the claimed 0.1: the claims do not hold")


def test_mu_at_or_above_one_is_refused(cert_path, keys, tmp_path, capsys):
    forged = forge(tmp_path, cert_path, keys, lambda c: c["claims"]["result"].update(
        mu_upper_peak=1.22, robustly_stable=False), resign="lab.key")
    refused(capsys, tmp_path, keys, forged, "μ upper peak 1.22 >= 1")


def test_a_fifo_a_device_and_a_huge_file_are_refused_without_reading_them(keys, tmp_path, capsys):
    fifo = tmp_path / "cert.fifo"
    os.mkfifo(fifo)
    done = []
    t = threading.Thread(target=lambda: done.append(
        hil(tmp_path / "f", "velocity:-3000", "60", *gated(keys, fifo))))
    t.start()
    t.join(30)
    assert done and done[0][0] == 2                 # refused at once, no hang
    assert "not a regular file" in capsys.readouterr().err
    refused(capsys, tmp_path, keys, "/dev/zero", "not a regular file")
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (certificate.MAX_CERT_BYTES + 1))
    refused(capsys, tmp_path, keys, big, f"at most {certificate.MAX_CERT_BYTES}")


def test_certify_bad_input(keys, tmp_path, capsys):
    key = ["--key", str(keys / "lab.key")]
    out = ["--out", str(tmp_path / "x.json")]
    assert main(["certify", "--controller", "passive", *key, *out]) == 2
    assert "the passive rig needs no certificate" in capsys.readouterr().err
    assert main(["certify", "--controller", str(tmp_path / "none.toml"), *key, *out]) == 2
    err = capsys.readouterr().err
    assert "none.toml: cannot be loaded" in err and len(err.strip().splitlines()) == 1
    bad = ss_file(tmp_path, "bad.toml", "A = [[0.7304026910486456]]", 'A = [["x"]]')
    assert main(["certify", "--controller", str(bad), *key, *out]) == 2
    assert "bad.toml: cannot be loaded" in capsys.readouterr().err
    slow = ss_file(tmp_path, "slow.toml", "Ts = 0.001", "Ts = 0.002")
    assert main(["certify", "--controller", str(slow), *key, *out]) == 2
    assert "Ts = 0.002 s differs from --Ts 0.001 s" in capsys.readouterr().err
    assert main(["certify", "--controller", "velocity:-3000", "--mass", "125:45", *key, *out]) == 2
    assert "reversed" in capsys.readouterr().err
    assert main(["certify", "--controller", "velocity:-3000", "--key", str(keys / "lab.pub"),
                 *out]) == 2
    assert "not an unencrypted PEM private key" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    with pytest.raises(certificate.CertificateError, match="no such file"):
        certificate.load(tmp_path / "missing.json")


def test_certify_refuses_a_mu_below_one_that_holds_at_the_grid_points_only(keys, tmp_path, capsys,
                                                                           monkeypatch):
    """When robstab's interval cover does not close, μ < 1 is only known at the grid points:
    certify signs nothing (the analysis runs for real; only its guarantee is withdrawn)."""
    import qcar.uncertainty.analysis as U

    real = U.robstab

    def grid_only(*a, **k):
        res = real(*a, **k)
        res.coverage, res.guarantee = None, "grid points only"
        return res

    monkeypatch.setattr(U, "robstab", grid_only)      # the analysis certify runs (qcar.uncertainty.analysis)
    out = tmp_path / "x.json"
    assert main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--key",
                 str(keys / "lab.key"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds at the 20 grid frequencies only" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


# ------------------------------------------------------------ state-space controllers (issue 10)

def test_a_state_space_certificate_binds_the_controller_as_it_runs(ss_cert):
    c = json.loads(ss_cert.read_text())["claims"]
    # What is hashed, written out independently: the controller as the runtime gets it, B and D
    # on all three sensor channels, y_trim defaulted to 0 (it uses z_C_dot only), Ts, the inputs.
    a = 0.7304026910486456
    canon = {"A": [[a]], "B": [[0.0, 0.0, 0.2695973089513544]], "C": [[-3000.0]],
             "D": [[0.0, 0.0, 0.0]], "Ts": 0.001, "inputs": ["z_C_ddot", "phi", "z_C_dot"],
             "y_trim": [0.0, 0.0, 0.0]}
    digest = hashlib.sha256(json.dumps(canon, sort_keys=True, separators=(",", ":")).encode())
    assert c["controller"] == {"kind": "statespace", "sha256": digest.hexdigest(), "spec": SS}
    # the sampled-data loop, no Padé loop delay, the grid up to just below Nyquist (pi/Ts)
    assert c["loop"] == {"Ts": 1e-3, "model": "qcar.uncertainty.discrete_closed_loop",
                         "hold": "zoh", "compute_delay_samples": 1, "pade_loop_delay": False,
                         "physical_delay_pade_order": 1}
    assert c["analysis"] == {"freqs": 20, "omega_range": [1.0, 0.999 * math.pi / 1e-3]}
    assert c["uncertainty"]["mass_range"] == [45.0, 125.0]
    assert c["result"]["robustly_stable"] is True and 0 < c["result"]["mu_upper_peak"] < 1


def test_the_state_space_claims_are_what_qcar_mu_reports(ss_cert, capsys):
    """certify's analysis set-up (uncertainty, LFR, grid, Ts) is qcar mu --controller's."""
    c = json.loads(ss_cert.read_text())["claims"]
    capsys.readouterr()
    assert main(["mu", "--controller", SS, "--freqs", "20", "--friction", "off", "--json"]) == 0
    [o] = json.loads(capsys.readouterr().out)
    assert o["loop"].startswith("sampled-data") and o["Ts"] == c["loop"]["Ts"]
    assert o["mu_upper_peak"] == pytest.approx(c["result"]["mu_upper_peak"], rel=1e-9)
    assert o["mu_lower_peak"] == pytest.approx(c["result"]["mu_lower_peak"], rel=1e-9)


def test_a_certified_state_space_controller_runs_gated_and_a_reformatted_file_is_the_same(
        ss_cert, keys, tmp_path):
    # The same controller written differently: no comments, all three inputs listed with zero
    # columns, y_trim given as its default, another description: what runs is identical.
    same = tmp_path / "same.toml"
    same.write_text('[controller]\ntype = "statespace"\ndescription = "renamed"\nTs = 1e-3\n'
                    'inputs = ["z_C_dot", "phi", "z_C_ddot"]\ny_trim = [0, 0, 0]\n'
                    'A = [[7.304026910486456e-1]]\nB = [[0.2695973089513544, 0, 0]]\n'
                    'C = [[-3e3]]\nD = [[0, -0.0, 0]]\n')
    for name, controller in (("ok", SS), ("same", str(same))):
        code, log = hil(tmp_path / name, controller, "60", *ss_gated(keys, ss_cert))
        assert code == 0, name
        summary = json.loads((log / "summary.json").read_text())
        gate = summary["gate"]
        # the rig's gate takes this friction-free proof only because its file says so, and the summary says it
        [weakened] = gate["policy_warnings"]
        assert "[minimum] friction = 'none' is below the default 'screening'" in weakened and "ff.gate.toml" in weakened
        assert any("friction none (rig minimum met, friction >= 'none'" in line for line in gate["verified"])
        claims = json.loads(ss_cert.read_text())["claims"]
        assert any(claims["controller"]["sha256"] in line for line in gate["verified"])
        assert any("re-verified" in line and "no optimisation" in line for line in gate["verified"])
        # the drive required the announced digest and saw it; no law check for state space
        assert summary["plant"]["gate"]["announced_digest"] == gate["announce"]
        assert summary["plant"]["gate"]["required_digest"] == gate["announce"]
        assert summary["ended"] == "completed" and summary["plant"]["faults"] == []
        assert summary["plant"]["commands"]["rejected"]["law"] == 0
        with open(log / "signals_plant.csv") as f:
            forces = [abs(float(row["F_set"])) for row in csv.DictReader(f)]
        assert max(forces) > 10.0               # the controller drove the actuator


@pytest.mark.parametrize("old, new, says", [
    # one coefficient changed by 2e-13 (relative): a different controller
    ("C = [[-3000.0]]", "C = [[-3000.0000000005]]", "some value differs (certify it anew)"),
    ("B = [[0.2695973089513544]]", "B = [[0.2695973089513545]]", "some value differs"),
    # a design point it did not have: the runtime would subtract it
    ('inputs = ["z_C_dot"]', 'inputs = ["z_C_dot"]\ny_trim = [0.001]', "some value differs"),
])
def test_an_edited_state_space_file_is_refused(ss_cert, keys, tmp_path, capsys, old, new, says):
    edited = ss_file(tmp_path, "edited.toml", old, new)
    refused(capsys, tmp_path, keys, ss_cert, says, controller=str(edited), ff=True)


def test_a_controller_sampled_at_another_rate_than_the_run_says_so(ss_cert, keys, tmp_path, capsys):
    edited = ss_file(tmp_path, "slow.toml", "Ts = 0.001", "Ts = 0.002")
    refused(capsys, tmp_path, keys, ss_cert, "differs from the run's --Ts 0.001 s",
            controller=str(edited), ff=True)


@pytest.mark.parametrize("controller, cert, says", [
    ("velocity:-3000", "ss", "certifies the state-space controller 'rig/controllers/example_ss.toml'"),
    ("passive", "ss", "certifies the state-space controller"),
    (SS, "velocity", "certifies controller velocity:-3000.0 exactly, not 'rig/controllers/"),
])
def test_a_certificate_of_the_other_kind_is_refused(ss_cert, cert_path, keys, tmp_path, capsys,
                                                    controller, cert, says):
    # example_ss.toml is velocity feedback -3000 behind a 50 Hz filter: close, but not certified
    refused(capsys, tmp_path, keys, ss_cert if cert == "ss" else cert_path, says,
            controller=controller, ff=True)


def test_a_state_space_run_outside_the_certified_masses_is_refused(ss_cert, keys, tmp_path, capsys):
    refused(capsys, tmp_path, keys, ss_cert, "--mass 130 kg is outside", controller=SS, mass="130", ff=True)


def _velocity_claims_for_the_ss_file(c, ss_cert):
    """A velocity certificate relabelled as the state-space one (its loop and grid kept)."""
    c["claims"]["controller"] = json.loads(ss_cert.read_text())["claims"]["controller"]


@pytest.mark.parametrize("edit, says", [
    (lambda c: c["claims"]["controller"].update(sha256="AB" * 32), "64 lowercase hex digits"),
    (lambda c: c["claims"]["controller"].update(sha256=12345), "64 lowercase hex digits"),
    (lambda c: c["claims"]["controller"].update(sha256="ab" * 31), "64 lowercase hex digits"),
    (lambda c: c["claims"]["controller"].update(gain=-3000.0), "must have exactly the entries"),
    (lambda c: c["claims"]["controller"].update(kind="pid"), "'velocity' or 'statespace'"),
    (lambda c: c["claims"].update(controller=["statespace"]), "'velocity' or 'statespace'"),
    (lambda c: c["claims"]["controller"].update(spec="x" * 300), "at most 256 characters"),
    (lambda c: c["claims"]["loop"].update(pade_loop_delay=0), "claims.loop.pade_loop_delay"),
    (lambda c: c["claims"]["loop"].update(compute_delay_samples=1.0), "must be of type int"),
    (lambda c: c["claims"]["loop"].update(delay_Ts=1.5), "must have exactly the entries"),
    (lambda c: c["claims"]["analysis"].update(omega_range=[1.0, 3000.0]), "omega_range must be"),
    # the loop model is a value, compared with what this runtime does
    (lambda c: c["claims"]["loop"].update(compute_delay_samples=0), "assumes the loop model"),
    (lambda c: c["claims"]["loop"].update(pade_loop_delay=True), "assumes the loop model"),
])
def test_schema_attacks_on_a_state_space_certificate(ss_cert, keys, tmp_path, capsys, edit, says):
    refused(capsys, tmp_path, keys, forge(tmp_path, ss_cert, keys, edit, resign="lab.key"), says,
            controller=SS, ff=True)


def test_a_velocity_certificate_relabelled_as_the_state_space_controller_is_refused(
        ss_cert, cert_path, keys, tmp_path, capsys):
    forged = forge(tmp_path, cert_path, keys, lambda c: _velocity_claims_for_the_ss_file(c, ss_cert),
                   resign="lab.key")
    refused(capsys, tmp_path, keys, forged, "claims.loop: must have exactly the entries",
            controller=SS, ff=True)


def test_an_optimistic_state_space_claim_is_re_analysed(ss_cert, keys, tmp_path, capsys):
    forged = forge(tmp_path, ss_cert, keys, lambda c: c["claims"]["result"].update(
        mu_upper_peak=0.1), resign="lab.key")
    refused(capsys, tmp_path, keys, forged, "above the claimed 0.1: the claims do not hold",
            controller=SS, ff=True)
    # the proof of a state-space claim cannot be re-run without the controller it names
    claims = json.loads(ss_cert.read_text())["claims"]
    with pytest.raises(certificate.CertificateError, match="can only be checked with the controller"):
        certificate.verify_proof(claims, qcar.Params.testrig(), qcar.controllers.VelocityFeedback(-3000.0))


# Issue 11 item 1: the certificate carries its proof -- the intervals that cover the whole
# frequency axis, each with its D-G scalings -- and the gate checks that proof, not a re-run.
def _proof_arrays(cert):
    import base64

    import numpy as np

    pr = cert["claims"]["proof"]
    shapes = proof_shapes(pr["n_intervals"], pr["rows"], pr["cols"])
    return {k: np.frombuffer(base64.b64decode(pr[k]), dtype=d).reshape(s).copy()
            for k, (d, s) in shapes.items()}


def _set_arrays(cert, arrays, n=None):
    import base64

    pr = cert["claims"]["proof"]
    if n is not None:
        pr["n_intervals"] = n
    for k, a in arrays.items():
        pr[k] = base64.b64encode(a.tobytes()).decode("ascii")


def test_the_proof_covers_the_whole_axis_and_proves_the_claimed_peak(cert_path, rig):
    cert = json.loads(cert_path.read_text())
    pr, res = cert["claims"]["proof"], cert["claims"]["result"]
    a = _proof_arrays(cert)
    # the reduced LFR's 4 delta_TP + Delta_act, and the friction screening's delta_f and its
    # describing-function error Delta_f (certify's default)
    assert pr["n_intervals"] == len(a["omega"]) >= 20 and (pr["rows"], pr["cols"]) == (7, 7)
    assert math.inf in a["omega"]                                  # the tail interval
    assert max(a["beta"]) == pytest.approx(res["mu_upper_peak"], rel=1e-12)
    assert res["mu_lower_peak"] <= res["mu_upper_peak"] < 1
    out = certificate.verify_proof(cert["claims"], rig)
    assert out == {"mu_upper": pytest.approx(res["mu_upper_peak"], rel=1e-12),
                   "n_intervals": pr["n_intervals"]}


def test_the_gate_checks_the_stored_proof_without_running_an_optimiser(cert_path, keys, tmp_path,
                                                                      monkeypatch):
    """No μ optimisation may run in the gate: mussv, robstab and the sweep are made to fail."""
    import qcar.robust as R
    import qcar.robust.analysis as A
    import qcar.uncertainty.analysis as U

    def forbidden(*a, **k):
        raise AssertionError("the gate ran an optimiser")

    for mod in (R, A, U):
        for name in ("robstab", "mussv", "mu_sweep"):
            if hasattr(mod, name):
                monkeypatch.setattr(mod, name, forbidden)
    monkeypatch.setattr(certificate_proof, "_VERIFIED", {})
    code, log = hil(tmp_path, "velocity:-3000", "60", *gated(keys, cert_path))
    assert code == 0


def _drop_interval(c):
    """Drop every interval that covers 50 rad/s (intervals may overlap: one alone may be redundant)."""
    a = _proof_arrays(c)
    w, r = a["omega"], a["radius"]
    keep = [j for j in range(len(w)) if not (w[j] - r[j] <= 50.0 <= w[j] + r[j] or w[j] == math.inf)]
    keep += [j for j in range(len(w)) if w[j] == math.inf]
    assert len(keep) < len(w)
    _set_arrays(c, {k: v[keep] for k, v in a.items()}, len(keep))


def _halve_bounds(c):
    a = _proof_arrays(c)
    a["beta"] = a["beta"] * 0.5          # claim half the bound with the same scalings
    _set_arrays(c, a)
    c["claims"]["proof"]["mu_upper"] *= 0.5
    c["claims"]["result"]["mu_upper_peak"] *= 0.5


def _break_scalings(c):
    a = _proof_arrays(c)
    a["D_l"][:, 0, 0] *= 1e3             # D_l no longer pairs with D_r: no longer a similarity
    _set_arrays(c, a)


@pytest.mark.parametrize("edit, controller, says", [
    (_drop_interval, "velocity:-3000", "are not covered"),
    (_halve_bounds, "velocity:-3000", "do not prove"),
    (_break_scalings, "velocity:-3000", "the stored proof does not hold"),
    (lambda c: c["claims"]["controller"].update(gain=-9000.0, spec="velocity:-9000.0"), "velocity:-9000",
     "the stored proof does not hold"),
])
def test_a_trusted_signer_with_a_wrong_proof_is_refused(cert_path, keys, tmp_path, capsys, monkeypatch,
                                                        edit, controller, says):
    monkeypatch.setattr(certificate_proof, "_VERIFIED", {})
    forged = forge(tmp_path, cert_path, keys, edit, resign="lab.key")
    refused(capsys, tmp_path, keys, forged, says, controller=controller)


@pytest.mark.parametrize("edit, says", [
    (lambda c: c["claims"].update(proof=None), "claims.proof: missing"),
    (lambda c: c["claims"]["proof"].update(D_l=c["claims"]["proof"]["D_l"][:-8]),
     "claims.proof.D_l: must be base64 of"),
    (lambda c: c["claims"]["proof"].update(n_intervals=10**9), "claims.proof.n_intervals"),
    (lambda c: c["claims"]["proof"].update(method="trust me"), "claims.proof.method"),
    (lambda c: _set_arrays(c, {"beta": _proof_arrays(c)["beta"] * math.nan}), "not a finite number"),
])
def test_schema_attacks_on_the_proof_are_refused(cert_path, keys, tmp_path, capsys, monkeypatch, edit,
                                                 says):
    monkeypatch.setattr(certificate_proof, "_VERIFIED", {})
    refused(capsys, tmp_path, keys, forge(tmp_path, cert_path, keys, edit, resign="lab.key"), says)


def test_a_state_space_certificate_carries_a_unit_circle_proof(ss_cert, rig):
    from qcar.plant.controllers import parse_controller_spec

    claims = json.loads(ss_cert.read_text())["claims"]
    assert claims["proof"]["dt"] == 1e-3 and claims["proof"]["n_intervals"] >= 10
    out = certificate.verify_proof(claims, rig, parse_controller_spec(SS))
    assert out["mu_upper"] == pytest.approx(claims["result"]["mu_upper_peak"], rel=1e-12)


def test_a_certificate_larger_than_a_gate_reads_is_not_signed(keys, rig, monkeypatch):
    """certify refuses what the gate's bounded reader would refuse unread (the covered friction
    test's proof makes certificates of megabytes): the bound lowered below this one's size."""
    from qcar.certificate import produce
    from qcar.plant.run import SafetyLimits

    args = (rig, "testrig", -3000.0, qcar.uncertainty.UncertaintySpec(), 1e-3, 20, SafetyLimits(),
            certificate.load_private_key(keys / "lab.key"))
    size = len((json.dumps(certificate.certify(*args), indent=2) + "\n").encode())
    monkeypatch.setattr(produce, "MAX_CERT_BYTES", size - 1)
    with pytest.raises(certificate.CertificateError, match=f"would be {size} bytes, above the {size - 1}"):
        certificate.certify(*args)
    monkeypatch.setattr(produce, "MAX_CERT_BYTES", size)
    assert certificate.certify(*args)["claims"]["proof"] is not None

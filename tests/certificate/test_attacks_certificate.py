"""The certifier and the gate attacked together: what `qcar certify` signs and what `qcar hil`'s
gate accepts are decided by the same code (qcar.certificate.policy), the gate file cannot lower
the floor silently, keys are handled as ssh handles them, certificates expire, and a controller
whose design point is no trim of the rig is never certified nor run."""
import json
import os
from datetime import datetime, timedelta, timezone

import pytest

import qcar
from qcar import certificate
from qcar.cli import main

SS = "rig/controllers/example_ss.toml"
SYNTH = "rig/controllers/mu_synth.toml"


@pytest.fixture(scope="module")
def cert_path(keys):
    path = keys / "cert.json"
    assert main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--key",
                 str(keys / "lab.key"), "--out", str(path)]) == 0
    return path


def hil(tmp_path, *extra, controller="velocity:-3000", mass="60"):
    log = tmp_path / "log"
    code = main(["hil", "--controller", controller, "--mass", mass, "--duration", "0.05",
                 "--log-dir", str(log), "--quiet", *extra])
    return code, log


def one_line(capsys, code, *words):
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, err
    return err


def resigned(keys, tmp_path, claims, name="forged.json"):
    path = tmp_path / name
    certificate.save(certificate.sign(claims, certificate.load_private_key(keys / "lab.key")), path)
    return path


def rig_with_gate(tmp_path, rig, text, name="lab"):
    rig_file = tmp_path / f"{name}.toml"
    rig.save(rig_file)
    gate = tmp_path / f"{name}.gate.toml"
    if text is not None:
        gate.write_text(text)
    return rig_file, gate


# ------------------------------------------------------------------ certify and the gate agree

def test_certify_of_a_60_100_kg_synthesised_controller_says_what_it_used_and_that_the_gate_refuses(
        tmp_path, keys, capsys):
    """The synthesised file says it was designed for 60-100 kg at 40 % strut and 20 % input
    uncertainty: certify takes that (and says so), and refuses before the analysis because the
    default gate requires the payload range, naming the gate's setting."""
    text = open(SYNTH).read()
    old = "mass_range = [\n    45.0,\n    125.0,\n]"
    assert old in text
    ctrl = tmp_path / "narrow.toml"
    ctrl.write_text(text.replace(old, "mass_range = [\n    60.0,\n    100.0,\n]"))
    out = tmp_path / "narrow-cert.json"
    code = main(["certify", "--controller", str(ctrl), "--freqs", "20", "--key", str(keys / "lab.key"),
                 "--out", str(out)])
    one_line(capsys, code, "m_C in [60, 100] kg, param_unc 0.4, input_unc 0.2, reduced LFR",
             "mass_range, param_unc, input_unc, lfr from", "[provenance]",
             "this rig's gate would refuse", "narrower than the rig requires [45, 125] kg",
             "`[minimum] mass_range`", "RIG.gate.toml", "nothing signed")
    assert not out.exists()


def test_the_gates_refusal_of_a_narrow_mass_range_names_the_gate_file_setting(tmp_path, keys, capsys,
                                                                                 cert_path, rig):
    claims = json.loads(cert_path.read_text())["claims"]
    claims["uncertainty"]["mass_range"] = [60.0, 100.0]
    forged = resigned(keys, tmp_path, claims)
    code, log = hil(tmp_path, "--certificate", str(forged), "--trust", str(keys / "lab.pub"))
    one_line(capsys, code, "narrower than the rig requires [45, 125] kg", "`[minimum] mass_range`",
             "RIG.gate.toml")
    assert not log.exists()
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n')
    code, log = hil(tmp_path, "--certificate", str(forged), "--rig", str(rig_file))
    one_line(capsys, code, f"`[minimum] mass_range` in {gate}")


def test_a_gate_that_accepts_less_says_so_at_certify_at_every_run_and_in_the_summary(
        tmp_path, keys, capsys, rig):
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                   'weaker_than_defaults = true\n[minimum]\nmass_range = [60.0, 100.0]\n')
    cert = tmp_path / "narrow.json"
    assert main(["certify", "--controller", "velocity:-3000", "--mass", "60:100", "--freqs", "20",
                 "--rig", str(rig_file), "--key", str(keys / "lab.key"), "--out", str(cert)]) == 0
    out = capsys.readouterr().out
    assert f"this rig's gate ({gate}) accepts it" in out
    assert "WARNING: this rig's gate asks less than the default gate: [minimum] mass_range = [60, 100]" in out
    for run in ("a", "b"):
        code, log = hil(tmp_path / run, "--certificate", str(cert), "--rig", str(rig_file))
        err = capsys.readouterr().err
        assert code == 0, err
        assert "WARNING: this rig's gate asks less than the default gate" in err and str(gate) in err
        warned = json.loads((log / "summary.json").read_text())["gate"]["policy_warnings"]
        assert len(warned) == 1 and "narrower than the default" in warned[0]


# ------------------------------------------------------------------ the gate file (RIG.gate.toml)

def test_a_gate_file_with_input_unc_0_does_not_lower_the_floor_silently(tmp_path, keys, capsys, cert_path,
                                                                         rig):
    """R = -7000 'certified' at --input-unc 0 with a gate file that asks for input_unc = 0."""
    claims = json.loads(cert_path.read_text())["claims"]
    claims["controller"].update(gain=-7000.0, spec="velocity:-7000.0")
    claims["uncertainty"]["input_unc"] = 0.0
    forged = resigned(keys, tmp_path, claims)
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                   '[minimum]\ninput_unc = 0\n')
    code, log = hil(tmp_path, "--certificate", str(forged), "--rig", str(rig_file),
                    controller="velocity:-7000")
    one_line(capsys, code, str(gate), "[minimum] input_unc = 0 is below the default 0.05",
             "weaker_than_defaults = true")
    assert not log.exists()


@pytest.mark.parametrize("make, says", [
    (lambda g: g.symlink_to(g.parent / "missing.toml"), "missing.toml', which does not exist"),
    (lambda g: g.mkdir(), "not a regular file"),
    (lambda g: os.mkfifo(g), "not a regular file"),
    (lambda g: g.write_text("minimum = 3\n"), "minimum = 3: must be a table [minimum]"),
    (lambda g: g.write_text("[minimum]\ninput_unc = 'x'\n"), "minimum.input_unc = 'x'"),
    (lambda g: g.write_text("[maximum]\nage_days = -1\n"), "maximum.age_days = -1"),
    (lambda g: g.write_text("weaker_than_defaults = 1\n"), "weaker_than_defaults = 1: must be true or false"),
    (lambda g: g.write_text("trusted_keys = 'lab.pub'\n"), "trusted_keys = 'lab.pub'"),
    (lambda g: g.write_text("[minimum]\nfriction = 'on'\n"),
     "minimum.friction = 'on': allowed are 'none', 'screening', 'absstab' (weakest first)"),
    (lambda g: g.write_text("[minimum]\nfriction = 'Screening'\n"), "minimum.friction = 'Screening': allowed are"),
    (lambda g: g.write_text("[minimum]\nfriction = true\n"), "minimum.friction = True: allowed are 'none'"),
    (lambda g: g.write_text("[minimum]\nfriction = 2\n"), "minimum.friction = 2: allowed are 'none'"),
])
def test_a_gate_file_that_is_not_a_readable_gate_file_is_an_error_not_the_defaults(
        tmp_path, keys, capsys, cert_path, rig, make, says):
    rig_file, gate = rig_with_gate(tmp_path, rig, None)
    make(gate)
    code, log = hil(tmp_path, "--certificate", str(cert_path), "--trust", str(keys / "lab.pub"),
                    "--rig", str(rig_file))
    one_line(capsys, code, str(gate), says)
    assert not log.exists()


# ------------------------------------------------------------------ the friction the proof must cover

@pytest.fixture(scope="module")
def ff_cert(keys, ff_rig):
    """A real friction-free certificate of velocity:-3000 (--friction off), signed at ``ff_rig``."""
    path = keys / "ff-cert.json"
    assert main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--friction", "off",
                 "--rig", str(ff_rig), "--key", str(keys / "lab.key"), "--out", str(path)]) == 0
    return path


def test_the_default_gate_refuses_a_friction_free_certificate_and_one_made_before_the_entry(
        tmp_path, keys, capsys, ff_cert, rig):
    claims = json.loads(ff_cert.read_text())["claims"]
    assert claims["uncertainty"]["friction"] == "none" and claims["result"]["robustly_stable"]
    code, log = hil(tmp_path, "--certificate", str(ff_cert), "--trust", str(keys / "lab.pub"))
    one_line(capsys, code, "friction model 'none' ('none': friction-free) is less than the rig requires",
             "friction >= 'screening'", "`[minimum] friction` of the rig's gate (default; set it in RIG.gate.toml "
             "next to the --rig file)", "certify it with `--friction on`",
             "set [minimum] friction = 'none' with weaker_than_defaults = true in RIG.gate.toml next to the --rig file")
    assert not log.exists()
    # a certificate made before claims.uncertainty.friction existed is friction-free: refused the same way
    del claims["uncertainty"]["friction"]
    old = resigned(keys, tmp_path, claims, "before.json")
    code, log = hil(tmp_path, "--certificate", str(old), "--trust", str(keys / "lab.pub"))
    one_line(capsys, code, "friction model none (the certificate has no friction entry) ('none': friction-free)",
             "friction >= 'screening'", "certify it with `--friction on`")
    # a gate file that says nothing of friction asks for the default, and the refusal names that file
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n')
    code, log = hil(tmp_path, "--certificate", str(ff_cert), "--rig", str(rig_file))
    one_line(capsys, code, "friction >= 'screening'", f"in {gate}")
    assert not log.exists()


def test_a_gate_that_takes_friction_free_proofs_runs_them_and_says_so_every_time(tmp_path, keys, capsys,
                                                                                 ff_cert, ff_rig):
    """At ff_rig both the friction-free certificate and the one without the entry re-verify and run
    (the entry-less one is read as friction-free, its proof the friction-free loop's), with the
    weakening in every summary."""
    claims = json.loads(ff_cert.read_text())["claims"]
    del claims["uncertainty"]["friction"]
    old = resigned(keys, tmp_path, claims, "before.json")
    for name, cert in (("ff", ff_cert), ("before", old)):
        code, log = hil(tmp_path / name, "--certificate", str(cert), "--rig", str(ff_rig))
        err = capsys.readouterr().err
        assert code == 0, err
        assert "WARNING: this rig's gate asks less than the default gate: [minimum] friction = 'none'" in err
        [weakened] = json.loads((log / "summary.json").read_text())["gate"]["policy_warnings"]
        assert "is below the default 'screening'" in weakened and str(ff_rig.with_suffix(".gate.toml")) in weakened


def test_a_gate_file_that_takes_friction_free_proofs_must_say_it_is_weaker(tmp_path, keys, capsys, ff_cert, rig):
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                   '[minimum]\nfriction = "none"\n')
    code, log = hil(tmp_path, "--certificate", str(ff_cert), "--rig", str(rig_file))
    one_line(capsys, code, str(gate), "[minimum] friction = 'none' is below the default 'screening'",
             "weaker_than_defaults = true")
    assert not log.exists()


def test_the_screening_passes_a_gate_that_asks_for_it_and_absstab_refuses_it(tmp_path, keys, capsys, cert_path,
                                                                             rig, monkeypatch):
    assert json.loads(cert_path.read_text())["claims"]["uncertainty"]["friction"] == "strut-damping-df-disc"
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                   '[minimum]\nfriction = "screening"\n')
    code, log = hil(tmp_path / "a", "--certificate", str(cert_path), "--rig", str(rig_file))
    err = capsys.readouterr().err
    assert code == 0 and "WARNING" not in err, err
    assert json.loads((log / "summary.json").read_text())["gate"]["policy_warnings"] == []
    strict, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                 '[minimum]\nfriction = "absstab"\n', name="strict")
    code, log = hil(tmp_path / "b", "--certificate", str(cert_path), "--rig", str(strict))
    one_line(capsys, code, "friction model 'strut-damping-df-disc' ('screening': the friction screening only) is "
             f"less than the rig requires (friction >= 'absstab': `[minimum] friction` in {gate})",
             "certify it with `--friction absstab` (velocity feedback only)",
             f"or lower `[minimum] friction` in {gate}")
    assert not log.exists()
    # certify asks the same question before its analysis, and signs nothing
    import qcar.certificate.produce as produce
    monkeypatch.setattr(produce, "analyse", lambda *a: pytest.fail("the analysis ran"))
    out = tmp_path / "screened.json"
    code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--rig", str(strict),
                 "--key", str(keys / "lab.key"), "--out", str(out)])
    one_line(capsys, code, "friction strut-damping-df-disc: this rig's gate would refuse the certificate",
             "friction >= 'absstab'", str(gate), "nothing signed")
    assert not out.exists()


def test_certify_friction_off_refuses_to_sign_for_a_gate_that_requires_the_screening(tmp_path, keys, capsys, rig,
                                                                                     monkeypatch):
    import qcar.certificate.produce as produce
    monkeypatch.setattr(produce, "analyse", lambda *a: pytest.fail("the analysis ran"))
    rig_file, gate = rig_with_gate(tmp_path, rig, '[minimum]\nfriction = "screening"\n')
    for where, extra in (("RIG.gate.toml next to the --rig file", []), (str(gate), ["--rig", str(rig_file)])):
        out = tmp_path / "ff.json"
        code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--friction", "off", *extra,
                     "--key", str(keys / "lab.key"), "--out", str(out)])
        one_line(capsys, code, "friction none: this rig's gate would refuse the certificate: friction model 'none'",
                 "friction >= 'screening'", "certify it with `--friction on`",
                 f"weaker_than_defaults = true in {where}", "nothing signed")
        assert not out.exists()


def test_a_rig_without_strut_friction_takes_a_friction_free_proof_by_default(tmp_path, keys, capsys, rig):
    """friction.model = "none": the rig has no stick-slip to cover, and qcar mu can only analyse it
    friction-free, so its default gate asks for no friction model (and says nothing is weaker)."""
    rig_file, _ = rig_with_gate(tmp_path, rig.replace(**{"friction.model": "none"}), None, name="smooth")
    cert = tmp_path / "smooth.json"
    assert main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--friction", "off",
                 "--rig", str(rig_file), "--key", str(keys / "lab.key"), "--out", str(cert)]) == 0
    out = capsys.readouterr().out
    assert "friction none" in out and "this rig's gate (defaults) accepts it" in out and "WARNING" not in out
    code, log = hil(tmp_path, "--certificate", str(cert), "--trust", str(keys / "lab.pub"), "--rig", str(rig_file))
    err = capsys.readouterr().err
    assert code == 0 and "WARNING" not in err, err
    assert json.loads((log / "summary.json").read_text())["gate"]["policy_warnings"] == []


def test_every_friction_model_a_certificate_can_name_has_a_level():
    """The gate's table covers every name the uncertainty model writes (a new test is one entry there),
    lists only names a certificate can carry, and credits a name it does not know with no more than
    its screening."""
    from qcar.certificate import policy
    from qcar.uncertainty.spec import FRICTION_TESTS, UncertaintySpec

    written = {UncertaintySpec(friction=f, friction_test=t).friction_name()
               for f in (False, True) for t in FRICTION_TESTS if f or t == "none"}
    assert written <= set(policy.FRICTION_LEVEL_OF_CLAIM)
    for name, level in policy.FRICTION_LEVEL_OF_CLAIM.items():
        spec = UncertaintySpec.from_claims({"mass_range": [45.0, 125.0], "param_unc": 0.0, "input_unc": 0.05,
                                            "lfr": "reduced", "order": 2, "friction": name})
        # only a test proved over the whole set is more than the screening
        assert level == ("none" if not spec.friction else
                         "absstab" if spec.friction_test == "zames-falb-covered" else "screening")
    assert policy.friction_level("strut-damping-df-disc+some-new-test") == "screening"
    assert policy.friction_level("something-else") == "none"
    assert policy.FRICTION_LEVELS == ("none", "screening", "absstab")


@pytest.mark.parametrize("minimum, refused_below", [("none", []), ("screening", ["none"]),
                                                     ("absstab", ["none", "screening"])])
def test_each_minimum_refuses_exactly_the_models_below_it(minimum, refused_below):
    from qcar.certificate import policy

    gate = policy.Policy(min_friction=minimum, min_mass_range=(45.0, 125.0))
    for name, level in policy.FRICTION_LEVEL_OF_CLAIM.items():
        unc = {"mass_range": [45.0, 125.0], "param_unc": 0.0, "input_unc": 0.05, "lfr": "reduced", "order": 2,
               "friction": name}
        why = policy.uncertainty_refusals(unc, gate)
        assert bool(why) == (level in refused_below), (name, why)


# ------------------------------------------------------------------ what certify signs, keys, age

@pytest.mark.parametrize("option, says", [
    (["--watchdog-cycles", "1000000000"], "--watchdog-cycles 1000000000: must be an integer in [1, 10000]"),
    (["--sensor-loss-cycles", "20000"], "--sensor-loss-cycles 20000: must be an integer in [1, 10000]"),
    (["--ramp-rate", "10"], "--ramp-rate 10 N/s: the stop ramp from the force limit"),
])
def test_certify_does_not_sign_safety_limits_the_run_refuses(tmp_path, keys, capsys, option, says):
    out = tmp_path / "wd.json"
    code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", *option,
                 "--key", str(keys / "lab.key"), "--out", str(out)])
    one_line(capsys, code, says)
    assert not out.exists()
    code, log = hil(tmp_path, "--no-gate", *option)             # qcar hil refuses them too
    assert code == 2 and not log.exists()


def test_certify_does_not_write_a_certificate_its_rigs_gate_would_refuse_at_once(tmp_path, keys, capsys, rig):
    """A gate that takes no certificate older than 0 days refuses every one: certify says so and
    writes nothing."""
    rig_file, gate = rig_with_gate(tmp_path, rig, "[maximum]\nage_days = 0\n")
    out = tmp_path / "now.json"
    code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--rig", str(rig_file),
                 "--key", str(keys / "lab.key"), "--out", str(out)])
    one_line(capsys, code, "this rig's gate would refuse the certificate", "older than the rig allows (0 days",
             f"`[maximum] age_days` in {gate}", "nothing written")
    assert not out.exists()


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o666, 0o604])
def test_a_private_key_others_can_read_is_refused_as_ssh_does(tmp_path, keys, capsys, mode):
    key = tmp_path / "lab.key"
    key.write_bytes((keys / "lab.key").read_bytes())
    os.chmod(key, mode)
    out = tmp_path / "x.json"
    code = main(["certify", "--controller", "velocity:-3000", "--freqs", "20", "--key", str(key),
                 "--out", str(out)])
    one_line(capsys, code, f"mode {mode:04o}", f"chmod 600 {key}")
    assert not out.exists()


def test_every_key_of_a_two_key_pub_file_is_trusted(tmp_path, keys, capsys, cert_path):
    both = tmp_path / "both.pub"
    both.write_bytes((keys / "other.pub").read_bytes() + (keys / "lab.pub").read_bytes())
    code, _ = hil(tmp_path, "--certificate", str(cert_path), "--trust", str(both))
    err = capsys.readouterr().err
    assert code == 0, err
    junk = tmp_path / "junk.pub"
    junk.write_bytes((keys / "other.pub").read_bytes() + b"garbage\n" + (keys / "lab.pub").read_bytes())
    code, _ = hil(tmp_path / "j", "--certificate", str(cert_path), "--trust", str(junk))
    one_line(capsys, code, str(junk), "text outside the PEM blocks")


def test_certify_writes_valid_until_and_an_expired_certificate_is_refused(tmp_path, keys, capsys,
                                                                         cert_path):
    claims = json.loads(cert_path.read_text())["claims"]
    created = datetime.fromisoformat(claims["created"])
    assert datetime.fromisoformat(claims["valid_until"]) - created == timedelta(days=365)
    claims["created"] = (created - timedelta(days=30)).isoformat()
    claims["valid_until"] = (created - timedelta(days=1)).isoformat()
    forged = resigned(keys, tmp_path, claims)
    code, log = hil(tmp_path, "--certificate", str(forged), "--trust", str(keys / "lab.pub"))
    one_line(capsys, code, "expired: valid until", "claims.valid_until", "certify it anew")
    assert not log.exists()


def test_an_old_certificate_is_refused_by_the_rigs_maximum_age(tmp_path, keys, capsys, cert_path, rig):
    """A certificate without valid_until, 40 days old, on a rig whose gate takes 30 days at most."""
    claims = json.loads(cert_path.read_text())["claims"]
    del claims["valid_until"]
    claims["created"] = (datetime.now(timezone.utc) - timedelta(days=40)).isoformat(timespec="seconds")
    forged = resigned(keys, tmp_path, claims)
    rig_file, gate = rig_with_gate(tmp_path, rig, f'trusted_keys = ["{keys / "lab.pub"}"]\n'
                                   '[maximum]\nage_days = 30\n')
    code, log = hil(tmp_path, "--certificate", str(forged), "--rig", str(rig_file))
    one_line(capsys, code, "40.0 days ago: older than the rig allows (30 days", f"`[maximum] age_days` in {gate}")
    claims["created"] = (datetime.now(timezone.utc) + timedelta(days=2)).isoformat(timespec="seconds")
    code, log = hil(tmp_path, "--certificate", str(resigned(keys, tmp_path, claims, "future.json")),
                    "--trust", str(keys / "lab.pub"))
    one_line(capsys, code, "is in the future")


# ------------------------------------------------------------------ a design point far from any trim

ABSURD = """[controller]
type = "statespace"
Ts = 0.001
inputs = ["z_C_ddot", "phi", "z_C_dot"]
y_trim = [0.0, 1e300, 0.0]
A = [[0.7304026910486456]]
B = [[0.0, 0.0, 0.2695973089513544]]
C = [[-3000.0]]
D = [[0.0, 1e-9, 0.0]]
"""


def test_a_controller_with_y_trim_1e300_is_not_certified_and_never_runs_gated(tmp_path, keys, capsys,
                                                                               monkeypatch):
    ctrl = tmp_path / "absurd.toml"
    ctrl.write_text(ABSURD)
    out = tmp_path / "absurd.json"
    code = main(["certify", "--controller", str(ctrl), "--freqs", "20", "--key", str(keys / "lab.key"),
                 "--out", str(out)])
    one_line(capsys, code, "y_trim phi = 1e+300", "is not a trim of this rig", "nothing signed")
    assert not out.exists()
    # Signed all the same (a signer without this check): the gate refuses it, nothing is run.
    import qcar.certificate.produce as produce
    monkeypatch.setattr(produce, "design_point_mismatch", lambda *a: None)
    loaded = qcar.controllers.parse_controller_spec(str(ctrl))
    cert = produce.certify(qcar.Params.testrig(), "built-in", loaded, qcar.uncertainty.UncertaintySpec(
        m_range=(45.0, 125.0)), 1e-3, 20, certificate.SafetyLimits(),
        certificate.load_private_key(keys / "lab.key"))
    assert cert["claims"]["result"]["robustly_stable"]          # the linear analysis cannot see it
    certificate.save(cert, out)
    code, log = hil(tmp_path, "--certificate", str(out), "--trust", str(keys / "lab.pub"),
                    controller=str(ctrl))
    one_line(capsys, code, "y_trim phi = 1e+300", "is not a trim of this rig")
    assert not log.exists()                       # no frame sent: no saturated command

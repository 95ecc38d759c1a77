"""The covered friction test's proof stored in a certificate (claims.proof.friction): certify signs
the test its own analysis ran (once), the verification checks the stored multiplier and covers
with no LMI and no cover search, a tampered number is refused, and a certificate without the
stored proof verifies by running the test again.

One certificate for the module, over 104.5-105.5 kg at R = -3000 (well inside the covered
boundaries of docs/robust.md, about -6800 on 105-115 kg): its analysis runs the covered test, about
a minute, hence the slow mark on every test that uses it; the schema's and the encoding's tests
use a cover made by hand and are fast."""
import base64
import copy

import numpy as np
import pytest

pytest.importorskip("cvxpy")

from qcar import certificate  # noqa: E402
from qcar import uncertainty as U  # noqa: E402
from qcar.certificate import CertificateError  # noqa: E402
from qcar.certificate import proof as certificate_proof  # noqa: E402
from qcar.certificate.claims import FRICTION_PROOF_METHOD, check_schema, proof_shapes  # noqa: E402
from qcar.certificate.keys import load_private_key  # noqa: E402
from qcar.plant.run import SafetyLimits  # noqa: E402
from qcar.uncertainty import friction_cover  # noqa: E402

R = -3000.0
SPEC = U.UncertaintySpec(m_range=(104.5, 105.5), eta_c=0.0, eta_d=0.0, input_unc=0.05, friction=True,
                         friction_test="zames-falb-covered")


def _counting(monkeypatch, module, name):
    """Wrap module.name to count its calls (the real function runs)."""
    calls = []
    real = getattr(module, name)

    def counted(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(module, name, counted)
    return calls


@pytest.fixture(scope="module")
def cert(keys, rig):
    """The certificate, with the number of covered tests and LMI solves its certify ran."""
    import qcar.robust.absstab as absstab

    with pytest.MonkeyPatch.context() as mp:
        tests = _counting(mp, friction_cover, "covered_test")
        lmis = _counting(mp, absstab, "_solved")
        c = certificate.certify(rig, "testrig", R, SPEC, 1e-3, 20, SafetyLimits(),
                                load_private_key(keys / "lab.key"))
    return c, len(tests), len(lmis)


@pytest.fixture
def no_optimiser(monkeypatch):
    """Every LMI solve and every cover search of the friction test fails if called."""
    import qcar.robust.absstab as absstab

    def forbidden(*a, **kw):
        raise AssertionError("the verification ran an optimiser")

    monkeypatch.setattr(absstab, "_solved", forbidden)
    for name in ("covered_test", "friction_test", "robust_fdi", "robstab"):
        monkeypatch.setattr(friction_cover, name, forbidden)
    monkeypatch.setattr(certificate_proof, "_VERIFIED", {})


@pytest.mark.slow
def test_certify_signs_its_own_run_of_the_test_with_its_proof(cert, rig):
    c, n_tests, n_lmis = cert
    assert n_tests == 1 and n_lmis >= 1        # one run of the test: the pre-sign check ran none
    claims = check_schema(copy.deepcopy(c), "the certificate")
    fp = claims["proof"]["friction"]
    assert fp["method"] == FRICTION_PROOF_METHOD
    m = fp["multiplier"]
    assert len(m["causal"]) == len(m["anticausal"]) == 4
    assert sum(abs(x) for x in m["causal"] + m["anticausal"]) < m["m0"]
    assert 0 < fp["frequency_condition"]["level"] < 1 and fp["stability"]["margin"] > 1
    assert fp["frequency_condition"]["dt"] == 0.0 and fp["stability"]["dt"] == pytest.approx(1e-3 / 4)
    # the stored covers are the ones check_covered accepts on the loop rebuilt from the rig
    M, fdi, stab = certificate_proof.friction_proof(fp)
    assert friction_cover.check_covered(rig, SPEC, R, M, fdi, stab) == []


@pytest.mark.slow
def test_a_stored_friction_proof_verifies_without_an_lmi(cert, rig, no_optimiser):
    out = certificate.verify_proof(cert[0]["claims"], rig)
    assert out["mu_upper"] < 1


def _arrays(cover):
    shapes = proof_shapes(cover["n_intervals"], cover["rows"], cover["cols"])
    return {k: np.frombuffer(base64.b64decode(cover[k]), dtype=d).reshape(s).copy() for k, (d, s) in shapes.items()}


def _put(cover, arrays, n=None):
    for k, a in arrays.items():
        cover[k] = base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")
    if n is not None:
        cover["n_intervals"] = n


def _tap(fp):
    """The largest tap moved 0.05 towards zero: the multiplier stays in its class (its taps' sum
    falls), so only the frequency condition's cover can refuse it."""
    m = fp["multiplier"]
    side, j = max(((s, j) for s in ("causal", "anticausal") for j in range(len(m[s]))), key=lambda sj: abs(m[sj[0]][sj[1]]))
    c = m[side][j]
    assert abs(c) > 0.05
    m[side][j] = c - 0.05 * np.sign(c)


def _drop_fdi_interval(fp):
    cov = fp["frequency_condition"]
    a = _arrays(cov)
    keep = [j for j in range(cov["n_intervals"]) if j != cov["n_intervals"] // 2]
    _put(cov, {k: v[keep] for k, v in a.items()}, len(keep))


def _widen_stability_interval(fp):
    cov = fp["stability"]
    a = _arrays(cov)
    j = int(np.argmax(np.where(np.isfinite(a["omega"]), a["radius"], 0)))
    a["radius"][j] *= 3.0
    _put(cov, a)


def _lower_level(fp):
    fp["frequency_condition"]["level"] *= 0.5


def _stability_cover_as_fdi(fp):
    """The robstab cover (another block structure, M 8x8 at dt = h) put in the frequency
    condition's place: well-formed, but it fits no part of the frequency condition's loop."""
    fc = fp["frequency_condition"]
    fp["frequency_condition"] = {**{k: v for k, v in fp["stability"].items() if k != "margin"},
                                 "level": fc["level"], "fixed": fc["fixed"]}


@pytest.mark.slow
@pytest.mark.parametrize("edit, says", [
    (_tap, "frequency condition"),
    (_drop_fdi_interval, "frequency condition"),
    (_widen_stability_interval, "robust stability"),
    (_lower_level, "frequency condition"),
    (_stability_cover_as_fdi, "frequency condition"),
])
def test_a_tampered_friction_proof_is_refused(cert, rig, no_optimiser, edit, says):
    claims = copy.deepcopy(cert[0]["claims"])
    edit(claims["proof"]["friction"])
    check_schema({**cert[0], "claims": claims}, "the tampered certificate")     # well-formed: the check decides
    with pytest.raises(CertificateError, match="the stored proof of the friction's absolute-stability test") as err:
        certificate.verify_proof(claims, rig)
    assert says in str(err.value)


@pytest.mark.slow
def test_the_stored_proof_is_checked_on_the_loop_at_the_claims_sample_time(cert, rig, no_optimiser, monkeypatch):
    """The friction loop is rebuilt at claims.loop.Ts: the 1 ms loop's proof proves nothing about
    the loop sampled at 2 ms, and the verification hands the claims' Ts to the check."""
    from qcar.plant.controllers import parse_controller_spec

    claims = cert[0]["claims"]
    stored = certificate_proof.friction_proof(claims["proof"]["friction"])
    spec = certificate_proof.claims_spec(rig, claims["uncertainty"])
    ctrl = parse_controller_spec(f"velocity:{R:g}")
    assert U.friction_problems(rig, spec, ctrl, stored, Ts=1e-3) == []
    bad = U.friction_problems(rig, spec, ctrl, stored, Ts=2e-3)
    assert bad and "the stored proof of the friction's absolute-stability test" in bad[0]
    seen = []
    real = U.friction_problems
    monkeypatch.setattr(U, "friction_problems", lambda *a, **kw: seen.append(kw.get("Ts")) or real(*a, **kw))
    certificate.verify_proof(claims, rig)
    assert seen == [claims["loop"]["Ts"]] == [1e-3]


@pytest.mark.slow
def test_certify_at_another_sample_time_tests_the_friction_loop_at_that_sample_time(keys, rig, monkeypatch):
    """The same gain and range at Ts = 2 ms: μ stays below 1 (0.977), but the friction loop with
    twice the sampling delay has no multiplier at the middle mass, so nothing is proved; the
    1 ms loop's test (the module's certificate) would have passed it."""
    seen = []
    real = friction_cover.covered_test
    monkeypatch.setattr(friction_cover, "covered_test", lambda *a, **kw: seen.append(kw.get("Ts")) or real(*a, **kw))
    c = certificate.certify(rig, "testrig", R, SPEC, 2e-3, 20, SafetyLimits(), load_private_key(keys / "lab.key"))
    assert seen == [2e-3]
    assert c["claims"]["loop"]["Ts"] == 2e-3 and c["claims"]["result"]["mu_upper_peak"] < 1
    assert c["claims"]["result"]["robustly_stable"] is False and c["claims"]["proof"] is None


@pytest.mark.slow
def test_a_stored_proof_for_another_friction_model_is_refused(cert, rig, no_optimiser):
    claims = copy.deepcopy(cert[0]["claims"])
    claims["uncertainty"]["friction"] = SPEC.replace(friction_test="zames-falb").friction_name()
    with pytest.raises(CertificateError, match="a proof of the covered friction test is stored"):
        certificate.verify_proof(claims, rig)


@pytest.mark.slow
def test_a_certificate_without_the_stored_proof_verifies_by_running_the_test(cert, rig, monkeypatch):
    claims = copy.deepcopy(cert[0]["claims"])
    del claims["proof"]["friction"]
    monkeypatch.setattr(certificate_proof, "_VERIFIED", {})
    runs = _counting(monkeypatch, friction_cover, "covered_test")
    assert certificate.verify_proof(claims, rig)["mu_upper"] < 1
    assert len(runs) == 1


def _hand_made():
    """A covered test's parts made by hand (a skew cover of two blocks, a robstab cover at h)."""
    from types import SimpleNamespace

    from qcar.robust.absstab import Multiplier
    from qcar.robust.mu.intervals import Coverage, Interval

    rng = np.random.default_rng(3)
    c = lambda *s: rng.normal(size=s) + 1j * rng.normal(size=s)
    ivs = [Interval(w, r, 0.9, c(2, 2), c(2, 2), c(2, 2)) for w, r in ((0.5, 0.5), (np.inf, 0.9))]
    fdi = Coverage(upper=0.95, intervals=ivs, dt=0.0, fixed=(True, False), skew=0.8)
    stab = Coverage(upper=0.5, intervals=ivs[:1], dt=2.5e-4)
    M = Multiplier(1.0, np.array([0.1, -0.2, 0.05, 0.0]), np.array([0.3, 0.0, -0.01, 0.02]))
    return SimpleNamespace(multiplier=M, fdi=SimpleNamespace(coverage=fdi), stability=SimpleNamespace(coverage=stab,
                                                                                                     lower=2.0))


def test_the_stored_friction_proof_round_trips_exactly():
    from qcar.certificate.claims import _check_proof_schema

    test = _hand_made()
    mu = certificate_proof.proof_claims(test.stability.coverage)
    stored = certificate_proof.friction_proof_claims(test)
    _check_proof_schema({**mu, "friction": stored}, True)
    M, fdi, stab = certificate_proof.friction_proof(stored)
    want = test.multiplier
    assert M.m0 == want.m0 and (M.causal == want.causal).all() and (M.anticausal == want.anticausal).all()
    assert fdi.fixed == (True, False) and fdi.skew == 0.8 and fdi.dt == 0.0 and fdi.upper == 0.95
    assert stab.lower == 2.0 and stab.coverage.dt == 2.5e-4
    for got, made in ((fdi, test.fdi.coverage), (stab.coverage, test.stability.coverage)):
        assert len(got.intervals) == len(made.intervals)
        for a, b in zip(got.intervals, made.intervals):
            assert (a.omega, a.radius, a.beta) == (b.omega, b.radius, b.beta)
            assert all((getattr(a, k) == getattr(b, k)).all() for k in ("D_l", "D_r", "G"))


@pytest.mark.parametrize("edit, says", [
    (lambda f: f.update(method="trust me"), "claims.proof.friction.method"),
    (lambda f: f.pop("stability"), "claims.proof.friction: must have exactly the entries"),
    (lambda f: f["multiplier"].update(causal=[0.0] * 65), "claims.proof.friction.multiplier.causal"),
    (lambda f: f["multiplier"]["anticausal"].__setitem__(1, "0.1"), "claims.proof.friction.multiplier.anticausal[1]"),
    (lambda f: f["frequency_condition"].update(level=1.5), "claims.proof.friction.frequency_condition.level"),
    (lambda f: f["frequency_condition"].update(fixed=[1, 0]), "claims.proof.friction.frequency_condition.fixed"),
    (lambda f: f["frequency_condition"].update(D_l=f["frequency_condition"]["D_l"][:-8]),
     "claims.proof.friction.frequency_condition.D_l: must be base64 of"),
    (lambda f: f["stability"].pop("margin"), "claims.proof.friction.stability: must have exactly the entries"),
    (lambda f: f["stability"].update(n_intervals=10**9), "claims.proof.friction.stability.n_intervals"),
])
def test_a_malformed_friction_proof_is_refused_by_the_schema(edit, says):
    from qcar.certificate.claims import _check_proof_schema

    test = _hand_made()
    stored = certificate_proof.friction_proof_claims(test)
    edit(stored)
    with pytest.raises(CertificateError) as err:
        _check_proof_schema({**certificate_proof.proof_claims(test.stability.coverage), "friction": stored}, True)
    assert says in str(err.value)


def test_a_friction_cover_with_a_value_that_is_not_finite_is_refused():
    test = _hand_made()
    test.fdi.coverage.intervals[1].radius = float("nan")       # (an interval of that cover only)
    stored = certificate_proof.friction_proof_claims(test)
    with pytest.raises(CertificateError, match=r"claims\.proof\.friction\.frequency_condition\.radius: holds a value that is "
                                               "not a finite number"):
        certificate_proof.friction_proof(stored)


@pytest.mark.slow
def test_the_hil_gate_checks_the_stored_friction_proof_without_an_lmi(cert, keys, rig, tmp_path, capsys,
                                                                      no_optimiser):
    """qcar hil at a rig whose gate asks for absstab over this certificate's range: the drive is
    enabled with the LMI solver and the cover searches made to fail; with one tap of the stored
    multiplier moved (and signed again by the trusted key) it is refused, nothing written."""
    from qcar.certificate import save, sign
    from qcar.cli import main

    rig_file = tmp_path / "fc.toml"
    rig.save(rig_file)
    (tmp_path / "fc.gate.toml").write_text(f'trusted_keys = ["{keys / "lab.pub"}"]\nweaker_than_defaults = true\n'
                                           '[minimum]\nmass_range = [104.5, 105.5]\nfriction = "absstab"\n')

    def hil(path):
        log = tmp_path / f"log-{path.stem}"
        code = main(["hil", "--controller", f"velocity:{R!r}", "--mass", "105", "--duration", "0.2",
                     "--log-dir", str(log), "--quiet", "--rig", str(rig_file), "--certificate", str(path),
                     "--trust", str(keys / "lab.pub")])
        return code, log, capsys.readouterr().err

    good = tmp_path / "good.json"
    save(cert[0], good)
    code, log, err = hil(good)
    assert code == 0, err
    claims = copy.deepcopy(cert[0]["claims"])
    _tap(claims["proof"]["friction"])
    bad = tmp_path / "bad.json"
    save(sign(claims, load_private_key(keys / "lab.key")), bad)
    code, log, err = hil(bad)
    assert code == 2 and "the stored proof of the friction's absolute-stability test" in err, err
    assert len(err.strip().splitlines()) == 1 and not log.exists()

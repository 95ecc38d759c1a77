"""The campaign tests' signing keys and real certificates, made once per session: a lab key and
another one (``qcar keygen``), and certificates analysed, proved and signed by qcar.certificate.certify
(the code of ``qcar certify``) on narrow sets, so that they are cheap:

    light   velocity:-5000 over m_C 45..85 kg, strut +-40 %, input 0.05, friction screening on
    heavy   velocity:-14000 over m_C 124..125 kg, friction off: proved on the friction-free model, while the
            nonlinear rig with its stick-slip friction goes into a limit cycle there
"""
import pytest

import qcar
from qcar import certificate
from qcar.cli import main
from qcar.plant.run import SafetyLimits
from qcar.uncertainty import UncertaintySpec

P = qcar.Params.testrig()
SETS = {"light": (-5000.0, UncertaintySpec(m_range=(45.0, 85.0), eta_c=0.4, eta_d=0.4, input_unc=0.05,
                                           friction=True)),
        "heavy": (-14000.0, UncertaintySpec(m_range=(124.0, 125.0), input_unc=0.05, friction=False))}


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    assert main(["keygen", "--out", str(d / "lab")]) == 0
    assert main(["keygen", "--out", str(d / "other")]) == 0
    return d


@pytest.fixture(scope="session")
def certs(lab):
    """name -> path of a real signed certificate (SETS), each robustly stable with its proof."""
    key = certificate.load_private_key(lab / "lab.key")
    out = {}
    for name, (gain, spec) in SETS.items():
        cert = certificate.certify(P, "built-in test rig", gain, spec, 1e-3, 20, SafetyLimits(), key)
        assert cert["claims"]["result"]["robustly_stable"], (name, cert["claims"]["result"])
        out[name] = lab / f"{name}.json"
        certificate.save(cert, out[name])
    return out



# The evidence campaign: the light set's 16 corners (mass, spring, damper, input gain) and 2 samples,
# each on a 1 cm and a 5 cm bump and an ISO C road (54 runs), 2 s of road then the quiet road of the
# run verdict.
EVIDENCE_CAMPAIGN = ('name = "light-evidence"\n[struts]\nsamples = 2\nseed = 7\nsample_input = true\n'
                     '[roads]\nspecs = ["bump:0.01:0.5", "bump:0.05:0.5", "iso8608:C"]\nseeds = [1]\n'
                     '[run]\nduration = 2.0\n')
GATE = ('trusted_keys = ["lab.pub"]\nweaker_than_defaults = true\n[minimum]\nmass_range = [45.0, 85.0]\n'
        'param_unc = 0.4\n[require]\nnonlinear_evidence = true\nmin_runs = {min_runs}\nmax_bump_m = {bump}\n')


@pytest.fixture(scope="session")
def gated_rig(lab):
    """make(directory, name, min_runs, max_bump_m): a rig file (the test rig's values) whose gate
    trusts the lab key, takes certificates of 45..85 kg with a strut band of at least 40 % and
    requires nonlinear evidence of at least ``min_runs`` runs with bumps up to ``max_bump_m``."""
    def make(d, name, min_runs, bump):
        (d / f"{name}.toml").write_text(P.to_toml())
        (d / "lab.pub").write_bytes((lab / "lab.pub").read_bytes())
        (d / f"{name}.gate.toml").write_text(GATE.format(min_runs=min_runs, bump=bump))
        return d / f"{name}.toml"
    return make


@pytest.fixture(scope="session")
def evidence_rig(gated_rig, tmp_path_factory):
    """The evidence rig: at least 20 runs, bumps up to 5 cm."""
    return gated_rig(tmp_path_factory.mktemp("rig"), "lab", 20, 0.05)


@pytest.fixture(scope="session")
def evidenced(lab, evidence_rig):
    """``qcar certify --evidence RESULTS --evidence-campaign CAMPAIGN.toml`` of the light set on the
    evidence rig: (certificate path, results directory)."""
    d = evidence_rig.parent
    (d / "evidence.toml").write_text(EVIDENCE_CAMPAIGN)
    cert, res = d / "evidenced.json", d / "evidence-results"
    assert main(["certify", "--controller", "velocity:-5000", "--mass", "45:85", "--param-unc", "0.4",
                 "--freqs", "20", "--rig", str(evidence_rig), "--key", str(lab / "lab.key"), "--out", str(cert),
                 "--evidence", str(res), "--evidence-campaign", str(d / "evidence.toml"), "--workers", "1"]) == 0
    return cert, res

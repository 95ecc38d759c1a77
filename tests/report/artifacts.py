"""The report tests' inputs, made once per test session with the real commands: a key pair, a
signed certificate of velocity feedback (a narrow case: 20 frequencies), a short gated lockstep
HIL run under it, and a tiny campaign of it (the corners only, one bump of 1 s).

``from report.artifacts import artifacts`` (tests/ is on sys.path): ``artifacts(tmp_path_factory)``
returns an object with ``.keys`` (directory), ``.cert``, ``.hil`` (run directory), ``.campaign``
(results directory), ``.toml`` (the campaign file)."""
from __future__ import annotations

from types import SimpleNamespace

from qcar.cli import main

GAIN = "velocity:-3000"
_MADE: dict = {}


def artifacts(tmp_path_factory):
    if "all" not in _MADE:
        d = tmp_path_factory.mktemp("report-inputs")
        keys = d / "keys"
        keys.mkdir()
        assert main(["keygen", "--out", str(keys / "lab")]) == 0
        cert = d / "cert.json"
        assert main(["certify", "--controller", GAIN, "--freqs", "20", "--key", str(keys / "lab.key"),
                     "--out", str(cert)]) == 0
        hil = d / "hil"
        assert main(["hil", "--controller", GAIN, "--mass", "60", "--duration", "0.3", "--certificate", str(cert),
                     "--trust", str(keys / "lab.pub"), "--log-dir", str(hil), "--quiet"]) == 0
        toml = d / "tiny.toml"
        toml.write_text(f'name = "tiny"\ncertificate = "{cert}"\n[struts]\nsamples = 0\n'
                        '[roads]\nspecs = ["bump:0.05:0.5"]\n[run]\nduration = 1.0\n')
        camp = d / "campaign"
        assert main(["campaign", "run", str(toml), "--out", str(camp), "--workers", "1", "--quiet",
                     "--trust", str(keys / "lab.pub")]) == 0
        _MADE["all"] = SimpleNamespace(dir=d, keys=keys, cert=cert, hil=hil, campaign=camp, toml=toml)
    return _MADE["all"]

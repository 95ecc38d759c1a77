"""The certificate tests' signing keys: a lab key and another one (`keys / "lab.key"`,
`keys / "other.pub"`), made once per module with `qcar keygen`; and a rig file whose gate takes
friction-free proofs (`ff_rig`)."""
import pytest

from qcar.cli import main


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    assert main(["keygen", "--out", str(d / "lab")]) == 0
    assert main(["keygen", "--out", str(d / "other")]) == 0
    return d


@pytest.fixture(scope="module")
def ff_rig(keys, rig):
    """The test rig in a file (``keys / "ff.toml"``) whose gate trusts the lab key and takes
    friction-free proofs: ``[minimum] friction = "none"``, weaker than the default gate, and said so."""
    rig_file = keys / "ff.toml"
    rig.save(rig_file)
    (keys / "ff.gate.toml").write_text(f'trusted_keys = ["{keys / "lab.pub"}"]\nweaker_than_defaults = true\n'
                                       '[minimum]\nfriction = "none"\n')
    return rig_file

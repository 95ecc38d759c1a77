"""The fixtures every test directory shares: the rig, a road, a HIL session factory. Shared
helper functions are in helpers.py (importable from every test: this directory is on sys.path)."""
import os

import pytest

import qcar


@pytest.fixture(autouse=True)
def _working_directory_kept():
    """A test that leaves the process in another directory errors, naming itself, and the directory
    is put back: otherwise each later test that opens a relative path fails, far from the cause."""
    start = os.getcwd()
    yield
    try:
        now = os.getcwd()
    except FileNotFoundError:
        now = "a directory since removed"
    if now != start:
        os.chdir(start)
        pytest.fail(f"the test left the working directory at {now} (it started in {start})")


@pytest.fixture(scope="session")
def rig():
    """The paper's rig as shipped in rig/testrig.toml's defaults."""
    return qcar.Params.testrig()


@pytest.fixture(scope="session")
def road():
    return qcar.roads.parse_road_spec("iso8608:C", duration=4.0, seed=1)


@pytest.fixture
def make_session(tmp_path, rig, road):
    """Session(...) with the test rig, an ISO C road, velocity:-3000 and 1 s by default."""
    from qcar.hil.session import Session

    counter = iter(range(1000))

    def make(**kw):
        kw.setdefault("params", rig)
        kw.setdefault("mass", 45.0)
        kw.setdefault("road", road)
        kw.setdefault("controller", qcar.controllers.parse_controller_spec("velocity:-3000"))
        kw.setdefault("duration", 1.0)
        kw.setdefault("log_dir", tmp_path / f"run{next(counter)}")
        return Session(**kw)
    return make

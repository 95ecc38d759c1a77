"""The stability map: seeded brackets find what the wide bisection finds, the table's inside/outside
arithmetic on a hand-made case, and a tiny map end to end against a direct bisection of
qcar.simulate verdicts."""
from __future__ import annotations

import hashlib
import json

import pytest

import qcar
from qcar.campaign.bracket import bisect_seeded, bisect_wide, predict
from qcar.campaign.maptable import boundary_at, build, margin, nonlinear_min, sub_range_values
from qcar.cli import main

P = qcar.Params.testrig()


def _step_at(limit):
    """A loop that is stable exactly for R in [limit, 0], with a count of the evaluations."""
    calls = []

    def is_stable(R):
        calls.append(R)
        return R >= limit
    return is_stable, calls


@pytest.mark.parametrize("limit", [-7215.0, -12451.3, -19990.0, -150.0])
@pytest.mark.parametrize("seed_error", [0.0, 0.02, -0.02, 0.4, -0.4, 3.0])
def test_a_seeded_bracket_finds_the_wide_bisections_limit_whatever_the_seed(limit, seed_error):
    tol = 100.0
    seed = limit * (1 + seed_error)
    fn, _ = _step_at(limit)
    b = bisect_seeded(fn, seed, 0.03 * abs(seed), -20000.0, tol)
    assert b.R_unstable is not None and b.R_unstable < limit <= b.R_stable
    assert b.R_stable - b.R_unstable <= tol
    w = bisect_wide(_step_at(limit)[0], -20000.0, tol)
    assert abs(b.R_stable - w.R_stable) <= tol
    # every evaluation recorded, each on the side the loop says
    assert [ok for _, ok in b.trace] == [R >= limit for R, _ in b.trace] and len(b.trace) == b.evaluations
    # a seed within its step holds (clipped to the bracket's far end first); one far off widens
    assert b.seed == ("held" if abs(max(seed, -20000.0) - limit) < 0.03 * abs(seed) else "widened")


def test_a_good_seed_costs_fewer_evaluations_than_the_wide_bracket():
    fn, calls = _step_at(-12451.0)
    b = bisect_seeded(fn, -12300.0, 0.03 * 12300.0, -20000.0, 100.0)
    wide = bisect_wide(_step_at(-12451.0)[0], -20000.0, 100.0)
    assert b.seed == "held" and b.evaluations == len(calls) < wide.evaluations


def test_stable_down_to_the_far_end_and_no_seed():
    b = bisect_seeded(lambda R: True, -19000.0, 500.0, -20000.0, 100.0)
    assert (b.R_stable, b.R_unstable, b.seed) == (-20000.0, None, "widened")
    w = bisect_seeded(_step_at(-5000.0)[0], None, 0.0, -20000.0, 100.0)
    assert w.seed == "wide" and w.R_unstable < -5000.0 <= w.R_stable


def test_seed_prediction_follows_the_neighbours_slope():
    assert predict([], 55.0) is None
    assert predict([(45.0, -7000.0)], 55.0) == -7000.0
    assert predict([(45.0, -7000.0), (55.0, -8000.0)], 65.0) == pytest.approx(-9000.0)
    # the nearest two decide, in any order given
    assert predict([(85.0, -11000.0), (45.0, -7000.0), (75.0, -10500.0)], 95.0) == pytest.approx(-11500.0)
    # with a prior trend one neighbour is enough: the ratio limit / prior is carried over
    assert predict([(45.0, -7000.0)], 55.0, lambda m: -100.0 * m) == pytest.approx(-7000.0 * 55 / 45)
    # and with two, the ratio is extrapolated (here it falls by 0.1 per 10 kg)
    assert predict([(45.0, -4500.0), (55.0, -4950.0)], 65.0, lambda m: -100.0 * m) == pytest.approx(-0.8 * 6500)


def _hand_made():
    nl = [{"m_C": m, "road": road, "friction": fr, "R_stable": R, "R_unstable": R - 50.0}
          for m, road, fr, R in [(45.0, "a", "on", -7500.0), (45.0, "b", "on", -7200.0), (45.0, "a", "off", -7300.0),
                                 (55.0, "a", "on", -8000.0), (55.0, "b", "on", -8400.0),
                                 (65.0, "a", "on", -9000.0), (65.0, "b", "on", -9100.0)]]
    mu = [{"model": "off", "m_range": [45.0, 55.0], "R_stable": -6000.0},
          {"model": "off", "m_range": [55.0, 65.0], "R_stable": -8500.0},
          {"model": "screening", "m_range": [45.0, 55.0], "R_stable": -5400.0}]
    zf = [{"m_C": 45.0, "R_stable": -6900.0}, {"m_C": 55.0, "R_stable": -7000.0}, {"m_C": 65.0, "R_stable": -7100.0}]
    return {"nonlinear": nl, "mu": mu, "zames_falb": zf}


def test_the_tables_inside_outside_arithmetic_on_a_hand_made_case():
    data = _hand_made()
    assert nonlinear_min(data["nonlinear"]) == {45.0: (-7200.0, "b"), 55.0: (-8000.0, "a"), 65.0: (-9000.0, "a")}
    assert nonlinear_min(data["nonlinear"], "off") == {45.0: (-7300.0, "a")}
    off = sub_range_values(data, "off")
    # at 55 kg two sub-ranges certify: the stronger gain (-8500) is what a certificate allows there
    assert boundary_at(off, 55.0) == (-8500.0, (55.0, 65.0)) and boundary_at(off, 45.0) == (-6000.0, (45.0, 55.0))
    assert boundary_at(off, 70.0) is None
    # Zames-Falb per sub-range: the least negative of its grid masses
    assert sub_range_values(data, "zames-falb") == {(45.0, 55.0): -6900.0, (55.0, 65.0): -7000.0}
    # a sub-range counts only with the test at both of the map's masses around it
    assert sub_range_values({**data, "spec": {"masses": [45.0, 55.0, 65.0]},
                             "zames_falb": [data["zames_falb"][0], data["zames_falb"][2]]}, "zames-falb") == {}
    assert margin(-6000.0, -7500.0) == pytest.approx(20.0) and margin(-8000.0, -7500.0) == pytest.approx(-100 / 15)
    t = build(data)
    assert t["models"] == ["off", "screening", "zames-falb"]
    rows = {r["m_C"]: r for r in t["masses"]}
    b45 = rows[45.0]["boundaries"]
    assert b45["off"]["inside"] and b45["off"]["margin_pct"] == pytest.approx(100 * 1200 / 7200)
    assert b45["screening"]["margin_pct"] == pytest.approx(25.0)
    assert b45["zames-falb"]["R"] == -6900.0 and b45["zames-falb"]["margin_pct"] == pytest.approx(100 * 300 / 7200)
    b55 = rows[55.0]["boundaries"]
    assert b55["off"]["R"] == -8500.0 and b55["off"]["inside"] is False
    assert b55["off"]["margin_pct"] == pytest.approx(-100 * 500 / 8000)
    assert b55["zames-falb"]["R"] == -7000.0        # min(-6900, -7000) over the two sub-ranges at 55 kg
    assert rows[65.0]["boundaries"]["off"]["margin_pct"] == pytest.approx(100 * 500 / 9000)
    assert "screening" not in rows[65.0]["boundaries"]
    assert rows[45.0]["limiting_road"] == "b" and rows[45.0]["nonlinear_off_min"] == -7300.0


def _direct_limit(m, road, R_far, tol):
    """Plain bisection of qcar.simulate verdicts on [R_far, 0]: (stable, unstable)."""
    stable, unstable = 0.0, R_far
    while stable - unstable > tol:
        mid = 0.5 * (stable + unstable)
        sim = qcar.simulate(P, m, road=road, controller=f"velocity:{mid}", t_end=3.0)
        stable, unstable = (mid, unstable) if sim.stable else (stable, mid)
    return stable, unstable


def test_a_tiny_map_end_to_end_agrees_with_direct_bisection_of_simulate(tmp_path, capsys):
    out = tmp_path / "map.png"
    tol = 400.0
    assert main(["campaign", "map", "--out", str(out), "--mass", "45,55", "--roads", "bump:0.05:0.5",
                 "--friction", "on", "--boundaries", "none", "--tol", str(tol), "--workers", "1", "--quiet",
                 "--seed-nonlinear"]) == 0
    data = json.loads(out.with_suffix(".json").read_text())
    body = {k: v for k, v in data.items() if k != "file_sha256"}
    assert data["file_sha256"] == hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    assert data["csv_sha256"] == hashlib.sha256(out.with_suffix(".csv").read_bytes()).hexdigest()
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {r["m_C"]: r for r in data["nonlinear"]}
    assert sorted(rows) == [45.0, 55.0] and rows[55.0]["seed"] in ("held", "widened")
    road = qcar.roads.parse_road_spec("bump:0.05:0.5", duration=3.0, seed=1)
    for m, r in rows.items():
        s, u = _direct_limit(m, road, -20000.0, tol)
        # both brackets hold the limit, so their stable ends are within a tolerance
        assert 0 < r["R_stable"] - r["R_unstable"] <= tol and abs(r["R_stable"] - s) <= tol, (m, r, s, u)
        for R, stable in ((r["R_stable"], True), (r["R_unstable"], False)):
            assert qcar.simulate(P, m, road=road, controller=f"velocity:{R}", t_end=3.0).stable == stable
    assert rows[55.0]["R_stable"] < rows[45.0]["R_stable"]          # heavier takes more gain
    text = capsys.readouterr().out
    assert text.startswith("| m_C [kg] | bump 0.05 | nonlinear min (on) |")
    # the cache beside --out holds every bisection: a map from it alone computes nothing, same numbers
    again = tmp_path / "again.png"
    assert main(["campaign", "map", "--out", str(again), "--mass", "45,55", "--roads", "bump:0.05:0.5",
                 "--friction", "on", "--boundaries", "none", "--tol", str(tol), "--quiet", "--from-cache", "--seed-nonlinear",
                 "--cache", str(out.with_suffix(".cache"))]) == 0
    cached = json.loads(again.with_suffix(".json").read_text())
    assert [r["R_stable"] for r in cached["nonlinear"]] == [r["R_stable"] for r in data["nonlinear"]]
    assert all(r["cached"] for r in cached["nonlinear"]) and cached["missing"] == []
    assert capsys.readouterr().out.splitlines()[:4] == text.splitlines()[:4]     # header and both masses


@pytest.mark.parametrize("argv, says", [
    (["--boundaries", "mu"], "--boundaries 'mu': 'mu' is not one of off, screening, zames-falb"),
    (["--friction", "maybe"], "--friction 'maybe': 'maybe' is not one of on, off"),
    (["--mass", "30,45"], "--mass '30,45': 30 kg is outside the rig's payload range 45..125 kg"),
    (["--mass", "45", "--boundaries", "off"], "the boundaries need two masses or more"),
    (["--roads", "iso8608:Q"], "--roads 'iso8608:Q':"),
    (["--seed-step", "1.5"], "--seed-step 1.5: must be in (0, 1)"),
])
def test_map_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, says):
    assert main(["campaign", "map", "--out", str(tmp_path / "m.png"), "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qcar campaign: error: ") and says in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("out, says", [("missing/map.png", "does not exist"), (".", "is a directory")])
def test_map_refuses_a_bad_out_before_any_work(tmp_path, capsys, out, says):
    assert main(["campaign", "map", "--out", str(tmp_path / out), "--mass", "45", "--boundaries", "none",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qcar campaign: error: --out ") and says in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []

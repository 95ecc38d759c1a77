"""simulate_batch in SIMD lanes (lanes=4) against one case at a time (lanes=1, the reference): the
same table and the same signals, sample for sample, on a batch that mixes modes (stick and slip,
lift-off, a saturated drive, masses, roads, a diverging case, the quiet road's verdicts). The C++
test test_lanes checks more friction laws and both lane kernels."""
import numpy as np
import pytest

import qcar
from qcar.plant.simulation import _plant


def _mixed_batch(lanes):
    p = qcar.Params.testrig()
    roads = [qcar.roads.iso8608("C", 10.0, 1.0, seed=1), qcar.roads.bump(0.06, 0.5, speed=5.0, duration=1.0)]
    ctrls = ["passive", "velocity:-3000", "velocity:-60000", "velocity:40000"]
    return qcar.simulate_batch(p, [35.0, 45.0, 125.0], ctrls, roads, t_end=1.0, threads=2, keep_signals=True,
                               settle=4.0, lanes=lanes)


def test_lanes_equal_the_scalar_batch_on_mixed_modes():
    one, four = _mixed_batch(1), _mixed_batch(4)
    sig = [r.signals for r in one.results]
    assert any((s["stick"] > 0.5).any() for s in sig) and any((s["stick"] < 0.5).any() for s in sig)
    assert any((s["contact"] < 0.5).any() for s in sig)
    assert any((np.abs(s["F_cmd"]) > 2500.0).any() for s in sig)  # the drive clamps the command
    assert "diverged" in set(one["ended"]) and "settled" in set(one["verdict"])
    for key in one.columns:
        assert np.array_equal(one[key], four[key]), key
    for a, b in zip(one.results, four.results):
        for name, values in a.signals.items():
            assert np.array_equal(values, b.signals[name]), name  # bit for bit: NaN-free, so == is exact
    assert _plant.lane_isa() in ("avx2", "portable")


@pytest.mark.parametrize("lanes", [0, 2, 8, True, 4.0])
def test_lanes_must_be_1_or_4(lanes):
    p = qcar.Params.testrig()
    road = qcar.roads.iso8608("C", 10.0, 1.0, seed=1)
    with pytest.raises(ValueError, match="lanes"):
        qcar.simulate_batch(p, [45.0], ["passive"], [road], t_end=1.0, settle=0.0, lanes=lanes)

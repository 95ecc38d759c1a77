"""qcar mu's outputs agree with each other: --json and --plot carry one upper-bound curve, the JSON
says where it has a lower bound, and its shape does not depend on how many analyses it holds."""
import json

import numpy as np
import pytest

import qcar.io.report
from qcar.cli import main

# the user's command (with the friction-free model, which is where the screened bound of --json was
# more than twice the plotted one at 1000 rad/s)
USER = ["mu", "--controller", "velocity:-6000", "--mass", "60:125", "--param-unc", "0.3", "--input-unc", "0.1",
        "--friction", "off", "--freqs", "80"]


@pytest.fixture(scope="module")
def json_and_plot(tmp_path_factory):
    """(JSON alone, JSON with --plot, the curves the plot drew)."""
    import contextlib
    import io

    drawn = []
    real = qcar.io.report.plot_mu_bounds

    def record(curves, path, title="", **kw):
        drawn.extend(curves)
        real(curves, path, title, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(qcar.io.report, "plot_mu_bounds", record)
    outs = []
    try:
        for extra in ([], ["--plot", str(tmp_path_factory.mktemp("mu") / "mu.png")]):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
                assert main([*USER, "--json", *extra]) == 0
            outs.append(json.loads(buf.getvalue()))
    finally:
        mp.undo()
    return outs[0], outs[1], drawn


def test_user_compares_the_json_upper_bound_with_the_plot(json_and_plot):
    alone, with_plot, drawn = json_and_plot
    [a], [b] = alone, with_plot
    [(_, w, up, _)] = drawn
    # the JSON's curve is the plotted one, frequency by frequency, with or without --plot
    assert b["frequency_rad_s"] == list(np.asarray(w, float)) and b["mu_upper"] == list(np.asarray(up, float))
    assert a["frequency_rad_s"] == b["frequency_rad_s"]
    assert a["mu_upper"] == b["mu_upper"]
    # and the curve is consistent with the reported peak, proved on the whole axis: at least the
    # grid's largest bound
    assert max(a["mu_upper"]) <= a["mu_upper_peak"]


def test_user_reads_which_frequencies_have_a_lower_bound(json_and_plot):
    [o], _, _ = json_and_plot
    up, lo = o["mu_upper"], o["mu_lower"]
    assert len(lo) == len(up) == o["n_frequencies"]
    have = [k for k, v in enumerate(lo) if v is not None]
    assert o["n_mu_lower"] == len(have) >= 1
    assert "local maxima" in o["mu_lower_computed"] and "null elsewhere" in o["mu_lower_computed"]
    assert all(lo[k] <= up[k] for k in have)
    # the peak's lower bound is among them, at the upper bound's largest local maximum's band
    assert max(lo[k] for k in have) == pytest.approx(o["mu_lower_peak"], rel=1e-12)
    k_up = int(np.argmax(up))
    w = np.asarray(o["frequency_rad_s"])
    assert any(w[k_up] / 1.1 <= w[k] <= w[k_up] * 1.1 for k in have)


@pytest.mark.parametrize("gains", [["-3000"], ["-3000", "-5000"]])
def test_user_parses_the_json_of_one_gain_and_of_two_alike(gains, capsys):
    argv = ["mu", "--mass", "45:125", "--freqs", "20", "--json"]
    for g in gains:
        argv += ["--gain", g]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert isinstance(out, list) and [o["gain"] for o in out] == [float(g) for g in gains]
    for o in out:
        assert len(o["mu_upper"]) == len(o["frequency_rad_s"]) == o["n_frequencies"]


def test_user_reads_synth_and_mu_plots_on_one_frequency_axis(tmp_path, monkeypatch):
    """qcar synth --plot and qcar mu --plot draw over the same omega [rad/s] with the same label."""
    from types import SimpleNamespace

    from qcar.synthesis.plots import plot_check

    figs = []
    real = qcar.io.report.save_figure
    monkeypatch.setattr(qcar.io.report, "save_figure", lambda fig, path, *a, **k: (figs.append(fig),
                                                                                   real(fig, path, *a, **k)))
    w = np.geomspace(1.0, 3000.0, 30)
    up, lo = 0.5 + 0.1 * np.sin(np.log(w)), np.full(30, np.nan)
    plot_check(SimpleNamespace(rs_curve=(w, up, lo), rp_curve=(w, up + 0.2, lo)), tmp_path / "synth.png")
    qcar.io.report.plot_mu_bounds([("K", w, up, lo)], tmp_path / "mu.png")
    (synth,), (mu,) = figs[0].axes, figs[1].axes
    assert synth.get_xlabel() == mu.get_xlabel() == "frequency omega [rad/s]"
    assert np.array_equal(synth.lines[0].get_xdata(), w) and np.array_equal(mu.lines[0].get_xdata(), w)


def test_user_reads_why_an_analysis_of_real_parameters_has_no_lower_curve(capsys):
    """Strut uncertainty alone (all parameters real, a few of them): the peak lower bound is the
    destabilising point of the box search, and no frequency of the grid has one; the JSON says so."""
    assert main(["mu", "--gain", "-5000", "--input-unc", "0", "--param-unc", "0.3", "--friction", "off",
                 "--freqs", "20", "--json"]) == 0
    [o] = json.loads(capsys.readouterr().out)
    assert o["n_mu_lower"] == 0 and all(v is None for v in o["mu_lower"])
    assert "search over the parameter box" in o["mu_lower_computed"]
    assert 0 < o["mu_lower_peak"] <= o["mu_upper_peak"]

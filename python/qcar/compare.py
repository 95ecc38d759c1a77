"""Controllers side by side on the nonlinear rig (``qcar compare``), and the rig check: the
acceptance criteria of a synthesised controller against passive and velocity:-3000.

Every controller x mass x road (x road seed, for random roads) runs in one simulate_batch
call (parallel C++ threads). The table holds, per controller, mass and road, the mean over
the seeds of RMS chassis acceleration, travel and dynamic tyre load, the largest |F_act|, whether
every run is stable and the worst run verdict (qcar.plant.simulation.VERDICTS: settled, decaying,
limit cycle, growing, diverged).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qcar.plant.controllers import parse_controller_spec
from qcar.plant.roads import parse_road_spec
from qcar.plant.simulation import VERDICTS, simulate_batch

__all__ = ["Comparison", "compare", "rig_check", "RigCheck", "METRICS"]

METRICS = ("rms_acc", "rms_travel", "rms_tyre", "max_abs_F_act")


@dataclass
class Comparison:
    """``runs``: one dict per simulation (controller, m_C, road, seed, metrics, stable, verdict);
    ``table``: one dict per (controller, m_C, road), seeds aggregated; ``signals``: the
    SimResult of the first seed per (controller, m_C, road), for the time plots."""

    controllers: list
    masses: list
    roads: list
    runs: list = field(default_factory=list)
    table: list = field(default_factory=list)
    signals: dict = field(default_factory=dict)

    def row(self, controller: str, m_C: float, road: str) -> dict:
        for r in self.table:
            if r["controller"] == controller and r["m_C"] == m_C and r["road"] == road:
                return r
        raise KeyError(f"no row for {controller!r} at {m_C:g} kg on {road!r}")

    def _repr_html_(self) -> str:
        """A notebook's view: qcar compare's table (seed means; the ratio to the passive rig)."""
        from qcar.io import html

        rows = []
        for r in self.table:
            ratio = r.get("rms_acc_vs_passive")
            rows.append([r["controller"], float(r["m_C"]), r["road"], r["rms_acc"],
                         "" if ratio is None else f"{100 * (ratio - 1):+.1f} %", 1e3 * r["rms_travel"],
                         r["rms_tyre"], r["max_abs_F_act"], r["verdict"]])
        head = ["controller", "m_C [kg]", "road", "RMS z̈_C [m/s²]", "vs passive", "RMS travel [mm]",
                "RMS dyn. tyre load [N]", "max |F_act| [N]", "worst verdict"]
        return html.card(f"Comparison: {len(self.controllers)} controllers x {len(self.masses)} masses x "
                         f"{len(self.roads)} roads", html.table(rows, header=head))


def _road_cases(road_specs, seeds, duration, speed, Ts):
    """[(spec, seed, Road)]: random roads once per seed, deterministic ones once."""
    cases = []
    for spec in road_specs:
        random = spec.strip().lower().startswith("iso8608")
        for seed in (seeds if random else seeds[:1]):
            cases.append((spec, seed if random else None, parse_road_spec(spec, duration, seed=seed, dt=Ts,
                                                                         speed=speed)))
    return cases


def compare(p, controllers, masses, roads=("iso8608:C",), seeds=(1, 2, 3), duration: float = 10.0,
            speed: float = 10.0, Ts: float = 1e-3, dt: float = 1e-4, threads=None, progress=None,
            keep_signals: bool = True) -> Comparison:
    """Runs the grid and aggregates it (see the module docstring). ``controllers``: specs or
    qcar.controllers objects; ``roads``: road specs (qcar.roads.parse_road_spec)."""
    ctrls = [parse_controller_spec(c) for c in controllers]
    masses = [float(m) for m in masses]
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("compare needs at least one road seed")
    cases = _road_cases(list(roads), seeds, duration, speed, Ts)
    batch = simulate_batch(p, masses, ctrls, [c[2] for c in cases], t_end=duration, Ts=Ts, dt=dt,
                           threads=threads, keep_signals=keep_signals, progress=progress)
    out = Comparison([c.spec for c in ctrls], masses, list(roads))
    rows = batch.rows()
    k = 0
    for m in masses:                       # simulate_batch's case order: mass, controller, road
        for c in ctrls:
            for spec, seed, _ in cases:
                r = rows[k]
                run = {"controller": c.spec, "m_C": m, "road": spec, "seed": seed,
                       **{n: float(r[n]) for n in METRICS}, "stable": bool(r["stable"]), "ended": str(r["ended"]),
                       "verdict": str(r["verdict"]), "decay_rate": float(r["decay_rate"])}
                if keep_signals:   # the commanded force (F_act itself is clipped at the limit)
                    run["max_abs_F_cmd"] = float(np.max(np.abs(batch.results[k]["F_cmd"])))
                out.runs.append(run)
                key = (c.spec, m, spec)
                if keep_signals and key not in out.signals:
                    out.signals[key] = batch.results[k]
                k += 1
    for m in masses:
        for c in ctrls:
            for spec in roads:
                sel = [r for r in out.runs if r["controller"] == c.spec and r["m_C"] == m and r["road"] == spec]
                agg = {n: float(np.mean([r[n] for r in sel])) for n in METRICS[:3]}
                agg["max_abs_F_act"] = max(r["max_abs_F_act"] for r in sel)
                if keep_signals:
                    agg["max_abs_F_cmd"] = max(r["max_abs_F_cmd"] for r in sel)
                out.table.append({"controller": c.spec, "m_C": m, "road": spec, **agg, "seeds": len(sel),
                                  "stable": all(r["stable"] for r in sel),
                                  "verdict": max((r["verdict"] for r in sel), key=VERDICTS.index)})
    _add_ratios(out)
    return out


def _add_ratios(out: Comparison) -> None:
    """RMS figures relative to the passive rig on the same mass and road (when passive ran)."""
    for r in out.table:
        try:
            base = out.row("passive", r["m_C"], r["road"])
        except KeyError:
            return
        for n in METRICS[:3]:
            r[f"{n}_vs_passive"] = r[n] / base[n] if base[n] > 0 else float("nan")


# ----------------------------------------------------------------------------------------------
# the rig check: a synthesised controller's acceptance criteria on the nonlinear rig
# ----------------------------------------------------------------------------------------------
@dataclass
class RigCheck:
    """Each criterion: name -> (passed, measured value, limit, where), the worst over the
    masses; ``per_mass``: m_C -> {criterion: (passed, value, limit)} for the per-mass ones."""

    controller: str
    criteria: dict
    comparison: Comparison
    per_mass: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c[0] for c in self.criteria.values())

    def as_dict(self) -> dict:
        """The verdict as JSON: passed, each criterion and the per-mass figures."""
        return {"controller": self.controller, "passed": self.passed,
                "criteria": {k: {"passed": v[0], "value": float(v[1]), "limit": float(v[2]), "where": v[3]}
                             for k, v in self.criteria.items()},
                "per_mass": {f"{m:g}": {k: {"passed": v[0], "value": float(v[1]), "limit": float(v[2])}
                                        for k, v in c.items()} for m, c in self.per_mass.items()}}

    def lines(self) -> list[str]:
        out = [f"{'PASS' if ok else 'FAIL'}  {name}: {value:.4g} (limit {limit:.4g}) {where}"
               for name, (ok, value, limit, where) in self.criteria.items()]
        for m, crit in self.per_mass.items():
            out.append(f"  at {m:g} kg: " + ", ".join(f"{name} {v:.4g} {'PASS' if ok else 'FAIL'}"
                                                     for name, (ok, v, _) in crit.items()))
        return out


def _worst(rows, fn):
    """(value, row) with the largest fn(row) over rows."""
    vals = [(fn(r), r) for r in rows]
    return max(vals, key=lambda v: v[0])


def rig_check(p, controller, masses=(45.0, 85.0, 125.0), seeds=(1, 2, 3), duration: float = 10.0,
              speed: float = 10.0, corner: float = 0.4, threads=None) -> RigCheck:
    """The acceptance criteria on the nonlinear rig for ``controller``: 10 s of ISO 8608 class C at 10 m/s,
    three seeds, at 45/85/125 kg; per mass (seed means) RMS chassis acceleration at least 20 %
    below passive and below velocity:-3000, RMS travel and dynamic tyre load at most 10 % above
    passive, the commanded force inside the actuator's force limit; and every run stable (settled or
    decaying on the quiet road), also with the strut's spring and damper rates at the +-corner corners."""
    ctrl = parse_controller_spec(controller)
    specs = ["passive", "velocity:-3000", ctrl]
    cmp = compare(p, specs, masses, ["iso8608:C"], seeds, duration, speed, threads=threads, keep_signals=True)
    mine = [r for r in cmp.table if r["controller"] == ctrl.spec]
    where = lambda r: f"at {r['m_C']:g} kg"
    crit = {}
    v, r = _worst(mine, lambda r: r["rms_acc_vs_passive"])
    crit["RMS acceleration / passive"] = (v <= 0.8, v, 0.8, where(r))
    v, r = _worst(mine, lambda r: r["rms_acc"] / cmp.row("velocity:-3000", r["m_C"], r["road"])["rms_acc"])
    crit["RMS acceleration / velocity:-3000"] = (v < 1.0, v, 1.0, where(r))
    for n, label in (("rms_travel", "RMS travel / passive"), ("rms_tyre", "RMS dynamic tyre load / passive")):
        v, r = _worst(mine, lambda r, n=n: r[f"{n}_vs_passive"])
        crit[label] = (v <= 1.1, v, 1.1, where(r))
    # the command, not F_act: the actuator model clips F_act at the limit, so F_act cannot tell
    v, r = _worst(mine, lambda r: r["max_abs_F_cmd"])
    crit["max |F_cmd| [N]"] = (v <= p.actuator.force_max, v, p.actuator.force_max, where(r))
    unstable = [r for r in mine if not r["stable"]]
    crit["runs not stable (nominal strut)"] = (not unstable, len(unstable), 0,
                                               f"first: {unstable[0]['verdict']} at {unstable[0]['m_C']:g} kg"
                                               if unstable else "")
    n_bad, first = 0, ""
    for sc in (1 - corner, 1 + corner):
        for sd in (1 - corner, 1 + corner):
            pc = p.replace(**{"spring.c": p.spring.c * sc, "damper.d": p.damper.d * sd})
            c2 = compare(pc, [ctrl], masses, ["iso8608:C"], seeds[:1], duration, speed, threads=threads,
                         keep_signals=False)
            for r in c2.table:
                if not r["stable"]:
                    n_bad += 1
                    first = first or f"first: {r['verdict']}, c x {sc:g}, d x {sd:g} at {r['m_C']:g} kg"
    crit[f"runs not stable at the +-{100 * corner:g} % strut corners"] = (n_bad == 0, n_bad, 0, first)
    per_mass = {}
    for r in mine:
        v3000 = r["rms_acc"] / cmp.row("velocity:-3000", r["m_C"], r["road"])["rms_acc"]
        per_mass[r["m_C"]] = {"acc/passive": (r["rms_acc_vs_passive"] <= 0.8, r["rms_acc_vs_passive"], 0.8),
                              "acc/velocity:-3000": (v3000 < 1.0, v3000, 1.0),
                              "travel/passive": (r["rms_travel_vs_passive"] <= 1.1, r["rms_travel_vs_passive"], 1.1),
                              "tyre/passive": (r["rms_tyre_vs_passive"] <= 1.1, r["rms_tyre_vs_passive"], 1.1),
                              "max|F_cmd|": (r["max_abs_F_cmd"] <= p.actuator.force_max, r["max_abs_F_cmd"],
                                             p.actuator.force_max)}
    return RigCheck(ctrl.spec, crit, cmp, per_mass)

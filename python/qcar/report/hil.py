"""A HIL run's section (``qcar hil --log-dir``): how it ended, the gate's verdict, the faults,
the signals of both nodes over plant time, the drive's state, and the frames per CAN ID of
``bus.log``."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from qcar.io import html

from .figures import new_figure, thin
from .section import ReportError, Section

__all__ = ["section", "frames_per_id", "read_signals", "drive_states"]

# a candump -L line: (timestamp) channel ID#DATA (or ID##FLAGS DATA for CAN FD)
_FRAME = re.compile(rb"^\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]{1,8})#")


def section(path) -> Section:
    path = Path(path)
    from qcar.io.infiles import read_bytes

    from .detect import SUMMARY

    try:
        s = json.loads(read_bytes(path / "summary.json", SUMMARY, option="", error=ReportError).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ReportError(f"{path / 'summary.json'}: not readable ({exc})") from None
    cfg, gate, faults = s.get("config") or {}, s.get("gate") or {}, s.get("faults") or []
    ended = s.get("ended", "?")
    ok = ended == "completed" and not faults
    sim = s.get("sim_time_s")
    verdict = (f"{ended} after {html.num(sim, unit='s')} plant time, {len(faults)} fault(s)"
               + (f": {s['error']}" if s.get("error") else ""))
    title = f"HIL run: {cfg.get('controller', '?')} at {html.num(cfg.get('mass_kg'), unit='kg')}"
    sec = Section("hil", str(path), title, verdict, ok)
    sec.add(_gate(gate), _config(s, cfg))
    if faults:
        Ts = float(cfg.get("Ts_s") or 0.0)
        rows = [[f["kind"], f["code"], f["node"], f["tick"], f["tick"] * Ts, f["message"]] for f in faults]
        sec.add(html.table(rows, header=["fault", "code", "node", "tick", "t [s]", "message"], caption="Faults"))
    counts = s.get("fault_counts") or {}
    if counts:
        sec.add(html.fields([(k.replace("_", " "), json.dumps(v) if isinstance(v, dict) else v)
                             for k, v in counts.items()], caption="Fault counters"))
    plant = read_signals(path / "signals_plant.csv")
    ctrl = read_signals(path / "signals_controller.csv")
    if plant is None and ctrl is None:
        sec.note("no signals_plant.csv or signals_controller.csv in the run directory")
    for fig in _signal_figures(plant, ctrl):
        sec.add(fig)
    log = path / "bus.log"
    if log.is_file():
        sec.add(*_frames(log, float(sim or 0.0)))
    else:
        sec.note("no bus.log in the run directory")
    return sec


def _gate(gate: dict) -> str:
    if gate.get("no_gate"):
        return f"<p>{html.badge('gate: not checked (--no-gate)', None)} {html.esc(gate.get('note') or '')}</p>"
    passed = bool(gate.get("checked"))
    text = "gate passed: certificate verified" if passed else "gate did not pass"
    rows = [("certificate", gate.get("certificate") or "—"), ("gate", gate.get("note") or "—"),
            ("verified", "; ".join(map(str, gate.get("verified") or [])) or "—"),
            ("claims digest announced", gate.get("announce") or "—")]
    rows += [("policy warning", w) for w in gate.get("policy_warnings") or []]
    return f"<p>{html.badge(text, passed)}</p>" + html.fields(rows, caption="Gate")


def _config(s: dict, cfg: dict) -> str:
    rows = [(k, v if isinstance(v, (int, float, str, bool)) or v is None else json.dumps(v)) for k, v in cfg.items()]
    rows += [("started", s.get("started")), ("wall time", html.num(s.get("wall_time_s"), unit="s")),
             ("ticks", s.get("ticks")), ("frames logged", s.get("bus_frames_logged"))]
    return html.fields([(k, "—" if v is None else v if isinstance(v, str) else html.num(v)) for k, v in rows],
                       caption="Run")


def read_signals(path: Path) -> dict | None:
    """A node's signal CSV as name -> column (None when absent or empty)."""
    if not path.is_file():
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            names = fh.readline().strip().split(",")
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReportError(f"{path}: not a signal table qcar hil wrote ({exc})") from None
    if data.size == 0:
        return None
    if data.shape[1] != len(names):
        raise ReportError(f"{path}: {data.shape[1]} columns but {len(names)} names in its header")
    return {n: data[:, i] for i, n in enumerate(names)}


def _line(fig, t, y, name, unit, **kw):
    x, v = thin(t, y)
    fig.add_scatter(x=x, y=v, mode="lines", name=name, line=dict(width=1.2), **kw,
                    hovertemplate=f"t %{{x:.4f}} s<br>{name} %{{y:.5g}} {unit}<extra></extra>")


def _signal_figures(plant, ctrl) -> list:
    figs = []
    if plant is not None:
        t = plant["t"]
        fig = new_figure("Chassis and road (plant node)", "plant time t [s]", "displacement [mm]")
        _line(fig, t, 1e3 * (plant["z_C"] - plant["z_C"][0]), "z_C − z_C(0)", "mm")
        if "z_R" in plant:
            _line(fig, t, 1e3 * plant["z_R"], "road z_R", "mm")
        figs.append(fig)
        fig = new_figure("Forces", "plant time t [s]", "force [N]")
        _line(fig, t, plant["F_set"], "drive set-point F_set", "N")
        _line(fig, t, plant["F_act"], "actuator force F_act", "N")
        if ctrl is not None and "u" in ctrl:
            _line(fig, ctrl["t"], ctrl["u"], "controller command u", "N")
        figs.append(fig)
    if ctrl is not None:
        t = ctrl["t"]
        fig = new_figure("Sensor readings at the controller", "plant time t [s]", "reading")
        for name, label, scale, unit in (("y_acc", "acceleration z̈_C", 1.0, "m/s²"),
                                         ("y_vel", "velocity ż_C [mm/s]", 1e3, "mm/s")):
            if name in ctrl:
                _line(fig, t, scale * ctrl[name], label, unit)
        figs.append(fig)
    # the plant's table: it goes on through the stop sequence, after the controller's run ends
    source = plant if plant is not None and "statusword" in plant else ctrl
    if source is not None and "statusword" in source:
        figs.append(_state_figure(source["t"], source["statusword"]))
    return figs


def drive_states(statusword) -> list[str]:
    """The CiA 402 state of each statusword (its name; 'unknown' for a pattern of none)."""
    from qcar.hil.drive import state_of_statusword

    out = []
    for w in np.asarray(statusword, float):
        try:
            out.append(state_of_statusword(int(w)).name)
        except ValueError:
            out.append("unknown")
    return out


def _state_figure(t, statusword):
    from qcar.hil.drive import State

    order = [s.name for s in State] + ["unknown"]
    names = drive_states(statusword)
    level = np.array([order.index(n) for n in names], float)
    fig = new_figure("Drive state (CiA 402, from the statusword)", "plant time t [s]", "", height=320)
    x, y = thin(t, level)
    fig.add_scatter(x=x, y=y, mode="lines", line=dict(shape="hv", width=2), name="drive state",
                    text=[order[int(v)] for v in y], hovertemplate="t %{x:.4f} s<br>%{text}<extra></extra>")
    used = sorted(set(level.astype(int)))
    fig.update_yaxes(tickvals=used, ticktext=[order[i] for i in used])
    fig.update_layout(margin=dict(l=170))
    return fig


def frames_per_id(log: Path) -> dict[int, tuple[int, float, float]]:
    """CAN ID -> (frames, first and last timestamp) of a candump -L log, streamed line by line."""
    out: dict[int, list] = {}
    try:
        with open(log, "rb") as fh:
            for line in fh:
                m = _FRAME.match(line)
                if m is None:
                    continue
                ts, can_id = float(m.group(1)), int(m.group(2), 16)
                entry = out.get(can_id)
                if entry is None:
                    out[can_id] = [1, ts, ts]
                else:
                    entry[0] += 1
                    entry[2] = ts
    except OSError as exc:
        raise ReportError(f"{log}: cannot read it ({exc.strerror})") from None
    return {k: tuple(v) for k, v in sorted(out.items())}


def _names() -> dict[int, str]:
    """CAN ID -> message name in the rig's DBC ({} when it cannot be read)."""
    try:
        import cantools

        from qcar.hil.protocol import default_dbc_path

        db = cantools.database.load_file(str(default_dbc_path()), strict=False)
    except Exception:  # noqa: BLE001 -- the names are a label only; the counts stand without them
        return {}
    return {m.frame_id: m.name for m in db.messages}


def _frames(log: Path, sim_time: float) -> list:
    counts = frames_per_id(log)
    if not counts:
        return [f"<p class=\"note\">{html.esc(log)}: no frames</p>"]
    names = _names()
    ids = list(counts)
    labels = [f"0x{i:03X} {names.get(i, '')}".strip() for i in ids]
    n = [counts[i][0] for i in ids]
    fig = new_figure(f"Frames per CAN ID in bus.log ({sum(n)} frames)", "", "frames", height=360)
    fig.add_bar(x=labels, y=n, name="frames", hovertemplate="%{x}<br>%{y} frames<extra></extra>")
    fig.update_xaxes(type="category")
    rows = [[lab, c, c / sim_time if sim_time > 0 else None] for lab, c in zip(labels, n)]
    return [fig, html.table(rows, header=["CAN ID", "frames", "per second of plant time"])]

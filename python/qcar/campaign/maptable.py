"""The stability map's comparison table, its files and its figure.

At each mass m the nonlinear limit is the least negative stable limit over the roads with the
rig's friction on (the rig as it is: the road that limits the gain most). A boundary model's
value at m is the most negative of the certified gains of the sub-ranges that contain m (the
strongest feedback a certificate of that model allows at m). It is *inside* the nonlinear limit
when it is no more negative, and its margin is (R_boundary - R_nonlinear) / |R_nonlinear| in
percent: positive inside (how much of the rig's gain the certificate gives away), negative
outside (the certificate allows gains at which the rig oscillates or diverges).
The Zames–Falb value of a sub-range is the least negative of the test's limits at the masses of
the map inside it (a grid, not a proved cover in mass).
"""
from __future__ import annotations

import csv
import hashlib
import io
import json

__all__ = ["FAR_INSIDE", "nonlinear_min", "sub_range_values", "boundary_at", "margin", "build", "markdown",
           "write_files", "plot"]

FAR_INSIDE = 20.0      # [%] a boundary further inside than this is flagged as conservative
MODELS = {"off": "μ, friction off", "screening": "μ, friction screening", "zames-falb": "Zames–Falb (gridded)"}


def nonlinear_min(rows, friction: str = "on") -> dict:
    """{m_C: (R, road)}: per mass the least negative stable limit over the roads."""
    best = {}
    for r in rows:
        if r["friction"] != friction:
            continue
        m = r["m_C"]
        if m not in best or r["R_stable"] > best[m][0]:
            best[m] = (r["R_stable"], r["road"])
    return best


def sub_range_values(data: dict, model: str) -> dict:
    """{(lo, hi): R} of a boundary model: μ rows by sub-range; Zames–Falb from its masses."""
    if model in ("off", "screening"):
        return {tuple(r["m_range"]): r["R_stable"] for r in data["mu"] if r["model"] == model}
    at = {r["m_C"]: r["R_stable"] for r in data["zames_falb"]}
    masses = [float(m) for m in data.get("spec", {}).get("masses", sorted(at))]
    # a sub-range of the map counts only with the test at both its masses
    return {(lo, hi): max(at[lo], at[hi]) for lo, hi in zip(masses, masses[1:]) if lo in at and hi in at}


def boundary_at(values: dict, m: float):
    """(R, (lo, hi)): the most negative certified gain of the sub-ranges containing m (None if none)."""
    cands = [(R, rng) for rng, R in values.items() if rng[0] <= m <= rng[1]]
    return min(cands) if cands else None


def margin(R_boundary: float, R_nonlinear: float) -> float:
    """[%] positive: the boundary inside the nonlinear limit by that share of it; negative: outside."""
    return 100.0 * (R_boundary - R_nonlinear) / abs(R_nonlinear)


def build(data: dict) -> dict:
    """The table: per mass the nonlinear limits (each road, friction on and off), their minimum,
    and per boundary model its value, sub-range, inside/outside and margin; per sub-range each
    model's value."""
    nl_on, nl_off = nonlinear_min(data["nonlinear"], "on"), nonlinear_min(data["nonlinear"], "off")
    models = [m for m in MODELS if (m == "zames-falb" and data["zames_falb"]) or
              (m != "zames-falb" and any(r["model"] == m for r in data["mu"]))]
    values = {m: sub_range_values(data, m) for m in models}
    masses = sorted({r["m_C"] for r in data["nonlinear"]} | {r["m_C"] for r in data["zames_falb"]})
    rows = []
    for m in masses:
        row = {"m_C": m, "nonlinear": {}, "nonlinear_min": None, "limiting_road": None,
               "nonlinear_off_min": nl_off.get(m, (None,))[0], "boundaries": {}}
        for r in data["nonlinear"]:
            if r["m_C"] == m:
                row["nonlinear"][f"{r['road']} friction {r['friction']}"] = r["R_stable"]
        if m in nl_on:
            row["nonlinear_min"], row["limiting_road"] = nl_on[m]
        for model in models:
            at = boundary_at(values[model], m)
            if at is None:
                continue
            R, rng = at
            ref = row["nonlinear_min"]
            b = {"R": R, "sub_range": list(rng), "inside": None, "margin_pct": None}
            if ref is not None:
                b["inside"] = R >= ref
                b["margin_pct"] = margin(R, ref)
            row["boundaries"][model] = b
        rows.append(row)
    subs = sorted({rng for v in values.values() for rng in v})
    return {"models": models, "far_inside_pct": FAR_INSIDE, "masses": rows,
            "sub_ranges": [{"m_range": list(rng), **{m: values[m].get(rng) for m in models}} for rng in subs]}


def _r(v) -> str:
    return "–" if v is None else f"−{abs(v):.0f}" if v < 0 else f"{v:.0f}"


def _verdict(b: dict) -> str:
    if b["inside"] is None:
        return _r(b["R"])
    tag = "inside" if b["inside"] else "**outside**"
    far = " (> 20 %)" if b["inside"] and b["margin_pct"] > FAR_INSIDE else ""
    return f"{_r(b['R'])}: {tag} {abs(b['margin_pct']):.1f} %{far}"


def markdown(data: dict, table: dict) -> list[str]:
    """The per-mass table as Markdown (the one in docs/campaigns.md)."""
    keys = [f"{r} friction {f}" for f in data["spec"]["frictions"] for r in data["spec"]["roads"]]
    short = {k: k.replace("bump:", "bump ").replace(":0.5", "").replace("iso8608:", "ISO ")
             .replace(" friction on", "").replace(" friction off", " off") for k in keys}
    head = ["m_C [kg]"] + [short[k] for k in keys] + ["nonlinear min (on)"] + [MODELS[m] for m in table["models"]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for row in table["masses"]:
        cells = [f"{row['m_C']:g}"] + [_r(row["nonlinear"].get(k)) for k in keys] + [_r(row["nonlinear_min"])]
        cells += [_verdict(row["boundaries"][m]) if m in row["boundaries"] else "–" for m in table["models"]]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _csv_text(table: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    roads = sorted({k for row in table["masses"] for k in row["nonlinear"]})
    head = ["m_C"] + [f"R {k}" for k in roads] + ["R nonlinear min", "limiting road"]
    for m in table["models"]:
        head += [f"R {m}", f"{m} sub-range", f"{m} inside", f"{m} margin %"]
    w.writerow(head)
    for row in table["masses"]:
        cells = [row["m_C"]] + [row["nonlinear"].get(k, "") for k in roads]
        cells += [row["nonlinear_min"] if row["nonlinear_min"] is not None else "", row["limiting_road"] or ""]
        for m in table["models"]:
            b = row["boundaries"].get(m)
            cells += ["", "", "", ""] if b is None else [
                b["R"], "{:g}-{:g}".format(*b["sub_range"]), "" if b["inside"] is None else str(b["inside"]).lower(),
                "" if b["margin_pct"] is None else f"{b['margin_pct']:.2f}"]
        w.writerow(cells)
    return buf.getvalue()


def _digest(body: dict) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def write_files(data: dict, table: dict, json_path, csv_path, option: str = "--out") -> dict:
    """The table as CSV and everything as JSON, each written atomically; the JSON holds the CSV's
    SHA-256 and its own (``file_sha256``: of the JSON body without that field, sorted keys)."""
    from qcar.io.outfiles import atomic_write

    text = _csv_text(table)
    with atomic_write(csv_path, option) as fh:
        fh.write(text)
    body = {**data, "table": table, "csv_sha256": hashlib.sha256(text.encode()).hexdigest()}
    body["file_sha256"] = _digest(body)
    with atomic_write(json_path, option) as fh:
        fh.write(json.dumps(body, indent=1) + "\n")
    return body


def plot(data: dict, table: dict, path, option: str = "--out") -> None:
    """Nonlinear limits over m_C (a line per road, friction on solid, off dashed) and each boundary
    model as a step per sub-range; written atomically."""
    from qcar.io.report import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    by = {}
    for r in data["nonlinear"]:
        by.setdefault((r["road"], r["friction"]), []).append(r)
    for i, road in enumerate(data["spec"]["roads"]):
        for fr, style in (("on", "o-"), ("off", "s--")):
            rs = sorted(by.get((road, fr), []), key=lambda r: r["m_C"])
            if rs:
                ax.plot([r["m_C"] for r in rs], [r["R_stable"] for r in rs], style, color=f"C{i}", ms=3.5, lw=1.2,
                        alpha=1.0 if fr == "on" else 0.6, label=f"rig, {road}, friction {fr}")
    colors = {"off": "k", "screening": "C3", "zames-falb": "C5"}
    for model in table["models"]:
        for j, s in enumerate(table["sub_ranges"]):
            if s.get(model) is not None:
                ax.hlines(s[model], *s["m_range"], color=colors[model], lw=2.8,
                          label=f"certified: {MODELS[model]}" if j == 0 else None)
    ax.set_xlabel("chassis mass m_C [kg]")
    ax.set_ylabel("velocity feedback gain R [N s/m]")
    ax.set_title(f"stability map: nonlinear limits ({data['spec']['duration']:g} s road + quiet road) "
                 "and certified boundaries per sub-range", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="lower left", ncol=2)
    fig.tight_layout()
    save_figure(fig, path, option, dpi=110)

"""A campaign as data: the TOML file, the certificate it checks, and its cases.

A campaign draws samples of the certificate's uncertain model with ``qcar.robust.usample``
(the real atoms delta_TP, delta_c, delta_d; the corners of their cube first), converts each
to engineering units (trim-point mass m_C, strut rates c_C0, d_C0) and runs every controller x
road x seed on the nonlinear rig with those values. One sample is one chunk: one rig
parameter set, so one C++ batch call.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import tomllib

__all__ = ["CampaignError", "Campaign", "Chunk", "load", "from_dict", "chunks", "sample_params",
           "certificate_facts", "verify_certificate", "certified_controller", "build_roads"]


class CampaignError(ValueError):
    """A campaign file, certificate or results directory that cannot be used (exit code 2)."""


_KEYS = {
    "": {"name", "rig", "certificate", "controllers", "masses", "struts", "roads", "run"},
    "masses": {"range"},
    "struts": {"param_unc", "input_unc", "lfr", "samples", "seed", "corners", "sample_input"},
    "roads": {"specs", "seeds", "speed"},
    "run": {"duration", "Ts", "dt", "noise_seed", "settle", "solver"},
}
_FROM_CERTIFICATE = ("param_unc", "input_unc", "lfr")
# Random draws one campaign may ask for: each is a chunk of runs (its own task and Parquet file);
# 1e5 take about a minute to prepare, 1e7 would take hours and gigabytes before the first run.
MAX_SAMPLES = 100_000


@dataclass(frozen=True)
class Campaign:
    """Everything that decides the results (what `--resume` checks is unchanged)."""

    name: str
    rig: str | None                       # rig TOML path (None: the built-in test rig)
    certificate: str | None
    controllers: tuple
    mass_range: tuple
    param_unc: float = 0.0                # eta_c = eta_d of the uncertain model
    input_unc: float = 0.05               # the actuator input's uncertainty level (sampled with sample_input)
    lfr: str = "reduced"
    samples: int = 20                     # random draws besides the corners (at most MAX_SAMPLES)
    seed: int = 1
    corners: bool = True
    sample_input: bool = False            # also sample the input uncertainty as a static gain 1 + input_unc * delta_in
    roads: tuple = ("iso8608:C",)
    seeds: tuple = (1,)
    speed: float = 10.0
    duration: float = 5.0
    Ts: float = 1e-3
    dt: float = 1e-4
    noise_seed: int = 0
    settle: float = 16.0                  # quiet road for the run verdict (qcar.plant.simulation.QUIET_ROAD)
    solver: str = "fixed"

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]

    def params(self):
        import qcar

        return qcar.Params.from_toml(self.rig) if self.rig else qcar.Params.testrig()

    def uncertainty(self):
        from qcar.uncertainty import UncertaintySpec

        return UncertaintySpec(m_range=tuple(self.mass_range), eta_c=self.param_unc, eta_d=self.param_unc,
                               input_unc=self.input_unc, lfr=self.lfr)


@dataclass(frozen=True)
class Chunk:
    """One sample of the uncertain model in normalised and engineering units."""

    index: int
    corner: bool
    deltas: dict = field(default_factory=dict)   # delta_TP, delta_c, delta_d
    m_C: float = 0.0
    c_C0: float = 0.0
    d_C0: float = 0.0
    c_bar: float = 0.0
    d_bar: float = 0.0
    delta_in: float = 0.0        # the input uncertainty's sample (0: not sampled)
    input_gain: float = 1.0      # 1 + input_unc * delta_in: the factor on every commanded force


def _err(where, text):
    return CampaignError(f"{where}: {text}")


def load(path, certificate=None, trust=()) -> Campaign:
    """Reads a campaign TOML; relative rig/certificate paths are relative to the file.
    ``certificate`` (a path) replaces the file's certificate; it is verified as the gate verifies
    it, against the keys ``trust`` (public key files) and the rig's RIG.gate.toml lists."""
    from qcar.io.infiles import CAMPAIGN, read_text

    path = Path(path)
    text = read_text(path, CAMPAIGN, option="", error=CampaignError)
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as e:
        raise CampaignError(f"{path}: not a readable TOML file ({e or 'nested too deeply'})") from None
    for key in ("rig", "certificate"):
        if isinstance(data.get(key), str):
            data[key] = str((path.parent / data[key]).resolve())
    if certificate:
        data["certificate"] = str(Path(certificate).resolve())
    return from_dict(data, where=str(path), default_name=path.stem, trust=trust)


def from_dict(data: dict, where: str = "campaign", default_name: str = "campaign", trust=()) -> Campaign:
    """The campaign of a parsed TOML document; every bad value is a CampaignError naming its field.
    Its certificate, if any, must pass :func:`verify_certificate` (with the keys ``trust``)."""
    _check_keys(data, where)
    cert = certificate_facts(data["certificate"]) if data.get("certificate") else None
    struts, roads, run = data.get("struts", {}), data.get("roads", {}), data.get("run", {})
    kw = {"name": _text(data.get("name", default_name), f"{where}: name"),
          "rig": data.get("rig"), "certificate": data.get("certificate")}
    if cert:
        given = [k for k in _FROM_CERTIFICATE if k in struts]
        if given:
            raise _err(where, f"[struts] {', '.join(given)}: given by the certificate {cert['path']} "
                              "(the campaign samples the model the certificate used); remove them")
        kw.update(param_unc=cert["param_unc"], input_unc=cert["input_unc"], lfr=cert["lfr"])
    ctrls = data.get("controllers", [cert["controller"]] if cert else None)
    if not ctrls or not isinstance(ctrls, list) or not all(isinstance(c, str) for c in ctrls):
        raise _err(where, f"controllers = {ctrls!r}: a list of controller specs (e.g. [\"velocity:-5000\"]), "
                          "or a certificate to take it from")
    kw["controllers"] = tuple(_controller_spec(c, where) for c in ctrls)
    masses = data.get("masses", {}).get("range", cert["mass_range"] if cert else None)
    kw["mass_range"] = _mass_range(masses, where)
    for key, kind, lo, hi in (("param_unc", float, 0, 1), ("input_unc", float, 0, 1), ("samples", int, 0, MAX_SAMPLES),
                              ("seed", int, 0, 2 ** 63), ("corners", bool, None, None), ("lfr", str, None, None),
                              ("sample_input", bool, None, None)):
        if key in struts:
            kw[key] = _value(struts[key], kind, lo, hi, f"{where}: [struts] {key}", hi_open=kind is float)
    if kw.get("lfr", "reduced") not in ("reduced", "paper"):
        raise _err(where, f"[struts] lfr = {kw['lfr']!r}: allowed are reduced, paper")
    if "specs" in roads:
        specs = roads["specs"]
        if not (isinstance(specs, list) and specs and all(isinstance(s, str) for s in specs)):
            raise _err(where, f"[roads] specs = {specs!r}: a non-empty list of road specs (e.g. [\"iso8608:C\"])")
        kw["roads"] = tuple(specs)
    if "seeds" in roads:
        seeds = roads["seeds"]
        if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and s >= 0 for s in seeds)):
            raise _err(where, f"[roads] seeds = {seeds!r}: a non-empty list of integers >= 0")
        kw["seeds"] = tuple(seeds)
    if "speed" in roads:
        kw["speed"] = _value(roads["speed"], float, 0, 1e3, f"{where}: [roads] speed", lo_open=True)
    for key, lo, lo_open in (("duration", 0, True), ("Ts", 0, True), ("dt", 0, True), ("settle", 0, False)):
        if key in run:
            kw[key] = _value(run[key], float, lo, 1e5, f"{where}: [run] {key}", lo_open=lo_open)
    if "noise_seed" in run:
        kw["noise_seed"] = _value(run["noise_seed"], int, 0, 2 ** 63, f"{where}: [run] noise_seed")
    if "solver" in run:
        kw["solver"] = _value(run["solver"], str, None, None, f"{where}: [run] solver")
    camp = Campaign(**kw)
    _check_runnable(camp, where)
    if camp.certificate:
        verify_certificate(camp, trust)
    return camp


def _check_keys(data, where):
    for section, allowed in _KEYS.items():
        table = data if not section else data.get(section, {})
        if not isinstance(table, dict):
            raise _err(where, f"[{section}] must be a table")
        extra = set(table) - allowed
        if extra:
            name = f"[{section}] " if section else ""
            raise _err(where, f"{name}unknown key(s) {sorted(extra)}; allowed: {', '.join(sorted(allowed))}")


def _text(v, where):
    if not isinstance(v, str) or not v.strip():
        raise CampaignError(f"{where} = {v!r}: must be a non-empty string")
    return v


def _value(v, kind, lo, hi, where, lo_open=False, hi_open=False):
    """v as ``kind`` inside [lo, hi] (open ends as asked), else one line naming the field."""
    if kind is bool or kind is str:
        if not isinstance(v, kind):
            raise CampaignError(f"{where} = {v!r}: must be a {kind.__name__}")
        return v
    ok_type = isinstance(v, int) if kind is int else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok_type or not math.isfinite(v):
        raise CampaignError(f"{where} = {v!r}: must be {'an integer' if kind is int else 'a number'}")
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise CampaignError(f"{where} = {v!r}: must be in {interval}")
    return kind(v)


def _controller_spec(text, where):
    from qcar.plant.controllers import parse_controller_spec

    try:
        return parse_controller_spec(text).spec
    except ValueError as e:
        raise _err(where, f"controllers: {e}") from None


def _mass_range(v, where):
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                        for x in v) and v[0] < v[1]):
        raise _err(where, f"[masses] range = {v!r}: need [lo, hi] in kg with lo < hi (or a certificate)")
    return (float(v[0]), float(v[1]))


def _check_runnable(camp: Campaign, where):
    """Rig, uncertainty, roads and run options checked before any work is done."""
    from qcar.plant.params import ParamsError
    from qcar.plant.simulation import check_run_options, check_settle

    try:
        p = camp.params()        # parsed once: every later step checks against the same rig
    except (ParamsError, ValueError) as e:
        raise _err(where, f"rig: {e}") from None
    steps = (("[masses]/[struts]", lambda: camp.uncertainty().check(p)),
             ("[run]", lambda: check_run_options(p, camp.Ts, camp.dt, camp.solver, seed=camp.noise_seed)),
             ("[run]", lambda: check_settle(camp.settle)),
             ("[roads]", lambda: build_roads(camp)))
    for name, step in steps:
        try:
            step()
        except (ParamsError, ValueError) as e:
            raise _err(where, f"{name}: {e}") from None
    if camp.sample_input:
        from qcar.plant.controllers import Passive, VelocityFeedback, parse_controller_spec

        other = [c for c in camp.controllers if not isinstance(parse_controller_spec(c), (VelocityFeedback, Passive))]
        if other:
            raise _err(where, f"[struts] sample_input: the input gain is sampled for velocity feedback (and the "
                              f"passive rig) only, not {other}")
    if camp.param_unc > 0 and (len(p.spring.table_compression) or len(p.damper.table_velocity)):
        raise _err(where, "struts with tabulated spring/damper characteristics cannot be sampled yet "
                          "(c_C0, d_C0 are linear rates); use param_unc = 0 or linear characteristics")


def verify_certificate(camp: Campaign, trust=()) -> dict:
    """The claims of the campaign's certificate, verified as the HIL gate verifies one (the same
    code, qcar.certificate.verify): signed by a key the rig trusts (``trust``: public key files,
    and the trusted_keys of the rig's RIG.gate.toml), about the campaign's rig, one of its
    controllers exactly and its Ts, in date, and its proof re-checked. Not asked: the rig's minimum
    uncertainty (a campaign tests the claims of any certified set; it enables no drive).
    CampaignError (one line) otherwise."""
    from qcar import certificate

    path = camp.certificate
    p = camp.params()
    try:
        policy = certificate.Policy.for_rig(p, camp.rig, trust)
        claims = certificate.load(path)["claims"]
        ctrl = certified_controller(claims["controller"], camp, f"certificate {path}: it certifies")
        return certificate.verify(path, policy, p, ctrl, camp.Ts, minimum=False)
    except certificate.CertificateError as e:
        raise CampaignError(f"certificate {e}" if str(e).startswith(str(path)) else f"certificate {path}: {e}") \
            from None


def certified_controller(cc: dict, camp: Campaign, where: str):
    """The campaign's controller that the claims ``cc`` (claims.controller) name (velocity: the
    gain ``==``; a state-space file: the digest of the controller as loaded); CampaignError
    starting with ``where`` if it runs none."""
    from qcar.certificate import controller_claims
    from qcar.plant.controllers import parse_controller_spec

    key = "gain" if cc["kind"] == "velocity" else "sha256"
    for text in camp.controllers:
        ctrl = parse_controller_spec(text)
        try:
            mine = controller_claims(ctrl)
        except ValueError:                 # the passive rig: certified by nobody
            continue
        if mine["kind"] == cc["kind"] and mine[key] == cc[key]:
            return ctrl
    raise CampaignError(f"{where} {cc['spec']!r}, which is none of the campaign's controllers "
                        f"{list(camp.controllers)}")


def certificate_facts(path) -> dict:
    """What a campaign needs from a μ certificate JSON: controller, mass range, uncertainty, verdict.
    (The certificate's file format is the contract, read through qcar.certificate.load; its
    signature and proof are :func:`verify_certificate`'s.)"""
    from qcar import certificate

    try:
        cert = certificate.load(path)
    except ValueError as e:
        raise CampaignError(str(e)) from None
    claims = cert["claims"]          # certificate.load has checked the schema of every entry
    unc, res = claims["uncertainty"], claims["result"]
    try:
        facts = {"path": str(path), "controller": str(claims["controller"]["spec"]),
                 "mass_range": [float(m) for m in unc["mass_range"]],
                 "param_unc": float(unc["param_unc"]), "input_unc": float(unc["input_unc"]),
                 "lfr": str(unc["lfr"]), "mu_upper_peak": res["mu_upper_peak"],
                 "robustly_stable": bool(res["robustly_stable"]),
                 "params_sha256": claims["rig"]["params_sha256"]}
    except (KeyError, TypeError, ValueError) as e:
        raise CampaignError(f"{path}: certificate lacks or garbles {e} (controller, mass_range, "
                            "uncertainty.param_unc/input_unc)") from None
    return facts


# ------------------------------------------------------------------------------------------
# samples and the rig of each
# ------------------------------------------------------------------------------------------
def chunks(camp: Campaign, progress=None) -> list[Chunk]:
    """The corners of the real atoms' cube (if asked), then ``samples`` random draws of the
    certificate's uncertain plant model (usample's draws, seeded by ``seed``), in engineering
    units. ``progress`` as qcar.io.progress.hook: 1e5 samples take a while to prepare.

    With ``sample_input`` the actuator input's uncertainty is sampled too, as a static gain
    1 + input_unc * delta_in (delta_in in [-1, 1]): a member of the model's set, since its weight
    is at least input_unc at every frequency. delta_in is one more axis of the corners' cube and,
    for the draws, comes from a generator of its own, so the strut draws stay usample's."""
    import numpy as np

    from qcar import uncertainty as U
    from qcar.io.progress import hook
    from qcar.robust.uncertain import sample_values

    p, spec = camp.params(), camp.uncertainty()
    model = U.plant_lfr(p, spec).sys
    names = sorted(n for n, a in model.uncertainty.items() if hasattr(a, "lo"))  # the real atoms
    sampled_input = camp.sample_input and camp.input_unc > 0
    axes = names + (["delta_in"] if sampled_input else [])
    corners = list(itertools.product((-1.0, 1.0), repeat=len(axes))) if camp.corners else []
    total = len(corners) + camp.samples
    # usample's draws without the sampled systems it would also build (the runs need the
    # parameter values only; building 1e5 systems took minutes): the same generator, the same order
    rng = np.random.default_rng(camp.seed)
    rng_in = np.random.default_rng([camp.seed, 1])
    out, bar = [], hook(progress, "preparing samples", "sample")
    for i in range(total):
        if bar is not None and (i % 100 == 0 or i == total - 1):
            bar(i + 1, total)
        corner = i < len(corners)
        if corner:
            deltas = dict(zip(axes, corners[i]))
        else:
            vals = sample_values(model, rng)
            deltas = {n: float(vals[n]) for n in names}
            if sampled_input:
                deltas["delta_in"] = float(rng_in.uniform(-1.0, 1.0))
        d_in = deltas.pop("delta_in", 0.0)
        eng = U.worst_parameters(p, spec, deltas)   # normalised -> engineering (eq. 15, 18)
        out.append(Chunk(i, corner, {k: float(deltas.get(k, 0.0)) for k in ("delta_TP", "delta_c", "delta_d")},
                         eng["m_C"], eng["c_C0"], eng["d_C0"],
                         _ratio(eng["c_C0"], spec.eta_c, eng["delta_c"]),
                         _ratio(eng["d_C0"], spec.eta_d, eng["delta_d"]),
                         float(d_in), 1.0 + camp.input_unc * float(d_in)))
    return out


def _ratio(value, eta, delta):
    return value / (1 + eta * delta)


def sample_params(p, m_C: float, c_C0: float, d_C0: float):
    """The rig with spring rate c_C0 and strut damping d_C0 (damper + the friction's viscous part,
    as the linear model counts it), its free length set so that the trim at m_C is the nominal
    rig's (the uncertain model varies the rates at fixed trim points)."""
    import qcar

    tr = qcar.trim(p, m_C)
    visc = p.friction.d_visc if p.friction.model != "none" else 0.0
    if d_C0 - visc < 0:
        raise CampaignError(f"d_C0 = {d_C0:g} N s/m is below the friction's viscous part {visc:g} N s/m")
    return p.replace(**{"spring.c": c_C0, "damper.d": d_C0 - visc, "spring.free_length": tr.l_S0 + tr.F_S0 / c_C0})


def build_roads(camp: Campaign) -> list:
    """Road spec x seed (a road that does not depend on the seed, e.g. a bump, once)."""
    from qcar.plant.roads import parse_road_spec

    roads, seen = [], set()
    for spec in camp.roads:
        for seed in camp.seeds:
            r = parse_road_spec(spec, duration=camp.duration, seed=seed, speed=camp.speed)
            if r.name not in seen:
                seen.add(r.name)
                roads.append((spec, seed if "seed" in r.name else None, r))
    return roads

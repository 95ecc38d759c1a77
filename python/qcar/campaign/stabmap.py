"""The stability map: per mass the nonlinear rig's limit in R for several roads, friction on and
off, beside the certified boundary per mass sub-range of three models (qcar.campaign.stability
has the bisections, qcar.campaign.maptable the comparison and the files).

Cost. Every bisection is one Dask task (qcar.campaign.runner.connect). Limits change smoothly
with mass, so the bisections of one road and friction setting (and of one boundary model) form a
chain over the masses in order: each task starts once its neighbour has finished, from a narrow
bracket around the neighbours' limit extrapolated along the loop's friction-free linear limit
(qcar.campaign.bracket checks both ends and widens a wrong one). The chains run side by side; the expensive boundary chains get priority.
The nonlinear bisections are not seeded by default: a seeded bracket puts every run next to the
limit, where runs are slowest (a slow decay or a limit cycle runs the whole quiet road), which
eats part of what the fewer runs save (docs/benchmarks.md, "The stability map"); with
``seed_nonlinear`` they are chained too, the first mass seeded by the friction-free linear limit
of the loop (an eigenvalue bisection, milliseconds). Boundary results (minutes each) are kept in a cache
directory, keyed by everything that decides them (rig, sub-range or mass, options; not the seed,
which changes the result by less than the tolerance), so a second map reuses them; the nonlinear
limits are kept too, so that a map stopped half-way goes on where it was.
"""
from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from qcar.campaign.bracket import predict
from qcar.campaign.stability import FRICTION_SETTINGS, mu_limit, nonlinear_limit, rig_with_friction, zf_limit
from qcar.uncertainty.spec import FRICTION_CLAIMS

__all__ = ["ROADS", "BOUNDARIES", "MapSpec", "MapCache", "run_map", "sub_ranges", "linear_seed"]

ROADS = ("bump:0.01:0.5", "bump:0.02:0.5", "bump:0.05:0.5", "iso8608:C", "iso8608:D")
# the certified boundaries: today's friction-free μ, the friction screening μ, the Zames–Falb test
BOUNDARIES = ("off", "screening", "zames-falb")
CACHE_VERSION = 1
ZF_CHAIN = 3           # masses per Zames–Falb chain


@dataclass(frozen=True)
class MapSpec:
    """Everything that decides a map's numbers."""

    masses: tuple = (45.0, 55.0, 65.0, 75.0, 85.0, 95.0, 105.0, 115.0, 125.0)
    roads: tuple = ROADS
    frictions: tuple = FRICTION_SETTINGS
    boundaries: tuple = BOUNDARIES
    duration: float = 3.0        # [s] on the road, then the quiet road of the run verdict
    settle: float = 16.0         # [s] quiet road (the C++ run stops once the rig is at rest)
    road_seed: int = 1           # the random roads' seed
    R_far: float = -20000.0      # the wide bracket's far end [N s/m]
    tol: float = 100.0           # nonlinear bisection tolerance [N s/m]
    seed_step: float = 0.03      # a seeded bracket's half width, relative to the seed
    seeded: bool = True          # False: every bisection on the wide bracket (the reference)
    seed_nonlinear: bool = False  # the nonlinear bisections seeded too (fewer runs, but slower ones)
    mu_tol: float = 100.0        # μ bisection tolerance [N s/m]
    freqs: int = 220             # μ frequencies (qcar mu's default)
    param_unc: float = 0.0       # μ: strut uncertainty (qcar mu's default)
    input_unc: float = 0.05      # μ: input uncertainty (qcar mu's default, the paper's)
    zf_order: int = 4            # Zames–Falb: FIR multiplier orders 1..zf_order
    zf_tol: float = 250.0        # Zames–Falb bisection tolerance [N s/m] (each test takes minutes)

    def __post_init__(self):
        if len(self.masses) < 1 or list(self.masses) != sorted(set(self.masses)):
            raise ValueError(f"masses {self.masses!r}: need distinct masses in increasing order")
        for name, allowed in (("roads", None), ("frictions", FRICTION_SETTINGS), ("boundaries", BOUNDARIES)):
            vals = getattr(self, name)
            if allowed is not None and not set(vals) <= set(allowed):
                raise ValueError(f"{name} {vals!r}: allowed are {', '.join(allowed)}")
        if self.boundaries and len(self.masses) < 2:
            raise ValueError("the boundaries need at least two masses (a sub-range lies between neighbours)")
        if not (0 < self.seed_step < 1):
            raise ValueError(f"seed_step {self.seed_step!r}: must be in (0, 1)")

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()


def sub_ranges(masses) -> list[tuple[float, float]]:
    """The sub-ranges of the boundaries: between neighbouring masses of the map."""
    m = [float(v) for v in masses]
    return list(zip(m[:-1], m[1:]))


def linear_seed(p, m_C: float) -> float:
    """The friction-free linear limit of the sampled loop at m_C [N s/m]: the first nonlinear
    bisection's seed (with friction off the nonlinear limit is it within 1 %)."""
    from qcar.uncertainty.friction_absstab import linear_limit

    return float(linear_limit(p, m_C, tol=20.0))


# ---------------------------------------------------------------------------- the cache

class MapCache:
    """Boundary results as one JSON file per key in a directory (None: no cache). A file whose
    content does not hash to its recorded digest, or is of another key, is ignored."""

    def __init__(self, directory):
        self.dir = None if directory is None else Path(directory)

    @staticmethod
    def key(kind: str, rig_sha: str, **what) -> str:
        body = {"v": CACHE_VERSION, "kind": kind, "rig": rig_sha, **what}
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()

    def get(self, key: str) -> dict | None:
        if self.dir is None:
            return None
        path = self.dir / f"{key}.json"
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        res = data.get("result") if isinstance(data, dict) else None
        if data.get("key") != key or data.get("sha256") != _sha(res):
            return None
        return res

    def put(self, key: str, result: dict) -> None:
        if self.dir is None:
            return
        from qcar.io.outfiles import atomic_write

        self.dir.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.dir / f"{key}.json", "--cache") as fh:
            fh.write(json.dumps({"key": key, "sha256": _sha(result), "result": result}, indent=1) + "\n")


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------------------- the chains

@dataclass
class _Job:
    label: str
    what: dict                     # the row's identity (mass / sub-range, road, friction, model)
    fn: object
    args: tuple                    # without seed and step (the chain adds them)
    where: float                   # the mass the seed is predicted for
    scale_step: float              # step = scale_step * |seed|
    cache_key: str | None = None


@dataclass
class _Chain:
    name: str
    jobs: list
    priority: int = 0
    first_seed: float | None = None
    done: list = field(default_factory=list)    # (where, R_stable) of the finished jobs
    results: list = field(default_factory=list)
    next: int = 0

    def seed(self, job: _Job, prior=None) -> float | None:
        return predict(self.done, job.where, prior) if self.done else self.first_seed


def _nonlinear_chains(p, spec: MapSpec, roads: dict, rig_sha: str) -> list[_Chain]:
    chains = []
    seeded = spec.seeded and spec.seed_nonlinear
    seed0 = linear_seed(p, spec.masses[0]) if seeded else None
    for fr in spec.frictions:
        rig = rig_with_friction(p, fr)
        for name in spec.roads:
            jobs = [_Job(f"nonlinear {m:g} kg, {name}, friction {fr}", {"m_C": float(m), "road": name, "friction": fr},
                         nonlinear_limit, (rig, float(m), roads[name], spec.duration, spec.R_far, spec.tol, spec.settle),
                         float(m), spec.seed_step,
                         MapCache.key("nonlinear", rig_sha, m_C=float(m), road=name, friction=fr, duration=spec.duration,
                                      settle=spec.settle, road_seed=spec.road_seed, R_far=spec.R_far, tol=spec.tol))
                    for m in spec.masses]
            if seeded:
                chains.append(_Chain(f"{name}/{fr}", jobs, 0, seed0))
            else:   # every mass on its own: all of them side by side
                chains += [_Chain(f"{name}/{fr}/{j.where:g}", [j], 0, None) for j in jobs]
    return chains


def _boundary_chains(p, spec: MapSpec, rig_sha: str) -> list[_Chain]:
    chains = []
    ranges = sub_ranges(spec.masses)
    for model in [b for b in spec.boundaries if b in ("off", "screening")]:
        jobs = []
        for lo, hi in ranges:
            opts = dict(m_range=[lo, hi], param_unc=spec.param_unc, input_unc=spec.input_unc, freqs=spec.freqs,
                        tol=spec.mu_tol, R_far=spec.R_far,
                        # the screening by its model's name: a changed model misses the cache
                        friction=FRICTION_CLAIMS[True] if model == "screening" else False)
            jobs.append(_Job(f"mu {model} {lo:g}-{hi:g} kg", {"m_range": [lo, hi], "model": model}, mu_limit,
                             (p, (lo, hi), spec.param_unc, spec.input_unc, spec.R_far, spec.mu_tol, spec.freqs,
                              "reduced", model == "screening"),
                             0.5 * (lo + hi), 2 * spec.seed_step, MapCache.key("mu", rig_sha, **opts)))
        # the friction-free μ boundary lies near 0.85 of the linear limit on the light end
        chains.append(_Chain(f"mu/{model}", jobs, 2, 0.85 * linear_seed(p, ranges[0][0]) if spec.seeded else None))
    if "zames-falb" in spec.boundaries:
        # minutes per test: chains of ZF_CHAIN masses side by side, each seeded along its masses
        for k in range(0, len(spec.masses), ZF_CHAIN):
            jobs = [_Job(f"zames-falb {m:g} kg", {"m_C": float(m), "model": "zames-falb"}, zf_limit,
                         (p, float(m), spec.zf_order, spec.zf_tol), float(m), 2 * spec.seed_step,
                         MapCache.key("zf", rig_sha, m_C=float(m), order=spec.zf_order, tol=spec.zf_tol))
                    for m in spec.masses[k:k + ZF_CHAIN]]
            chains.append(_Chain(f"zames-falb/{k}", jobs, 1, None))
    return chains


def run_map(client, p, spec: MapSpec, cache: MapCache | None = None, progress: bool = False,
            compute: bool = True) -> dict:
    """Every chain's bisections on the Dask ``client``; the raw results (maptable.build makes the
    table). ``progress``: one line per finished bisection on stderr. ``compute`` False: only what
    the cache holds (``missing`` lists the rest; ``client`` may be None)."""
    from distributed import as_completed

    from qcar.certificate.claims import rig_digest
    from qcar.plant.roads import parse_road_spec

    cache = cache or MapCache(None)
    rig_sha = rig_digest(p)
    linear = {}

    def prior(m):   # the trend of every limit over the mass: the friction-free linear limit
        if m not in linear:
            linear[m] = linear_seed(p, m)
        return linear[m]

    roads = {r: parse_road_spec(r, duration=spec.duration, seed=spec.road_seed) for r in spec.roads}
    chains = _boundary_chains(p, spec, rig_sha) + _nonlinear_chains(p, spec, roads, rig_sha)
    total = sum(len(c.jobs) for c in chains)
    state = {"finished": 0, "t0": time.perf_counter()}
    pending, missing = {}, []
    ac = as_completed() if compute else ()

    def note(chain, job, res, cached=False):
        chain.results.append({**job.what, **res, "cached": cached})
        chain.done.append((job.where, res["R_stable"]))
        state["finished"] += 1
        if progress:
            R = res["R_stable"]
            print(f"[{state['finished']}/{total} {time.perf_counter() - state['t0']:.0f} s] {job.label}: "
                  f"R down to {R:.0f}{' (cached)' if cached else ''} ({res.get('seed', '')}, "
                  f"{res.get('seconds', 0.0):.1f} s)", file=sys.stderr, flush=True)

    def advance(chain):
        while chain.next < len(chain.jobs):
            job = chain.jobs[chain.next]
            chain.next += 1
            hit = cache.get(job.cache_key) if job.cache_key else None
            if hit is not None:
                note(chain, job, hit, cached=True)
                continue
            if not compute:
                missing.append(job.label)
                continue
            seed = chain.seed(job, prior) if spec.seeded else None
            step = job.scale_step * abs(seed) if seed is not None else 0.0
            fut = client.submit(job.fn, *job.args, seed=seed, step=step, pure=False, priority=chain.priority)
            pending[fut] = (chain, job)
            ac.add(fut)
            return

    for c in chains:
        advance(c)
    for fut in ac:
        chain, job = pending.pop(fut)
        res = fut.result()
        if job.cache_key:
            cache.put(job.cache_key, res)
        note(chain, job, res)
        advance(chain)
    out = {"spec": asdict(spec), "spec_digest": spec.digest(), "rig_sha256": rig_sha,
           "seconds": time.perf_counter() - state["t0"], "nonlinear": [], "mu": [], "zames_falb": []}
    for c in chains:
        key = "mu" if c.name.startswith("mu/") else "zames_falb" if c.name.startswith("zames-falb") else "nonlinear"
        out[key].extend(c.results)
    out["nonlinear"].sort(key=lambda r: (r["friction"], r["road"], r["m_C"]))
    out["mu"].sort(key=lambda r: (r["model"], r["m_range"][0]))
    out["zames_falb"].sort(key=lambda r: r["m_C"])
    out["nonmonotone"] = _nonmonotone(out["nonlinear"])
    out["missing"] = missing
    return out


def _nonmonotone(rows) -> list[dict]:
    """Where a nonlinear limit is less negative than at the lighter neighbour by more than the
    tolerance allows (the seeding assumes smooth limits; the searches stay right either way)."""
    flags = []
    by = {}
    for r in rows:
        by.setdefault((r["road"], r["friction"]), []).append(r)
    for (road, fr), rs in by.items():
        rs.sort(key=lambda r: r["m_C"])
        for a, b in zip(rs, rs[1:]):
            tol = 2 * (a["R_stable"] - (a["R_unstable"] if a["R_unstable"] is not None else a["R_stable"]) + 1.0)
            if b["R_stable"] > a["R_stable"] + tol and not math.isclose(b["R_stable"], a["R_stable"]):
                flags.append({"road": road, "friction": fr, "from": a["m_C"], "to": b["m_C"],
                              "R": [a["R_stable"], b["R_stable"]]})
    return flags

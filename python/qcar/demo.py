"""The main job (``qcar demo``) as steps a program can run, each a library call on a DemoSpec:

    simulations       the paper's rig at 45 kg, passive vs velocity feedback R = -3000 on an ISO 8608
                      class C road and a bump (RMS figures, paper-Fig.-8 plots)
    certify_gain      the μ certificate of that gain over the payload range, signed with a demo key
    gated_hil         a controller on the virtual rig over CAN, through the gate (3 s, lockstep)
    synthesise_demo   a controller for the whole payload range: one H-infinity K step on the
                      weighted rig plant (rig/weights.toml; the D-K iteration is qcar synth's default
                      and costs minutes), balanced truncation, Tustin at Ts
    certify_design    its robust-stability certificate on the sampled-data loop (the uncertainty the
                      design assumed, and the friction screening the default gate requires)
    compare_design    passive, velocity:-3000 and the controller at 45, 85 and 125 kg on ISO 8608 C

The design's robust-performance μ is not recomputed here (qcar mu --rp does it); the certificate
is the robust-stability proof the gate needs. The verb (qcar.cli.demo) prints what each returns.
"""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["DemoSpec", "simulations", "DemoKey", "demo_key", "certify_gain", "gated_hil", "synthesise_demo",
           "certify_design", "compare_design", "DESIGN_UNCERTAINTY", "CERT_FREQS"]

DESIGN_UNCERTAINTY = {"param_unc": 0.4, "input_unc": 0.2}   # the paper's 40 % strut, 20 % input (qcar synth's)
CERT_FREQS = 60          # frequencies of the demo's certificates
HIL_SECONDS = 3.0        # plant time of each gated HIL run [s]


@dataclass(frozen=True)
class DemoSpec:
    """What the demo runs on: the rig (``rig_path``: its file, None for the paper's rig), the output
    directory, the random road's length, the payload and the velocity-feedback gain."""

    params: object
    out: Path
    rig_path: str | None = None
    duration: float = 10.0
    mass: float = 45.0
    gain: float = -3000.0

    @property
    def rig_source(self) -> str:
        return self.rig_path or "built-in test rig"


@dataclass
class SimulationStep:
    trim: object                                   # qcar.Trim at the demo mass
    rows: list = field(default_factory=list)       # metrics rows, passive and active per road
    figures: list = field(default_factory=list)    # the paper-Fig.-8 plots written

    def changes(self) -> list[tuple[str, dict]]:
        """(active case, {metric: relative change vs passive in %}) per road."""
        keys = ("rms_z_C", "rms_acc", "rms_travel", "rms_tyre")
        return [(b["case"], {k: 100.0 * (b[k] / a[k] - 1.0) for k in keys}) for a, b in zip(self.rows[::2],
                                                                                           self.rows[1::2])]


def simulations(spec: DemoSpec, on_figure=None) -> SimulationStep:
    """Passive vs velocity feedback at spec.mass on an ISO 8608 class C road (spec.duration) and a
    5 cm bump; ``on_figure(path)`` after each plot is written."""
    import qcar
    from qcar.io.report import plot_passive_vs_active

    p, m, R = spec.params, spec.mass, spec.gain
    step = SimulationStep(qcar.trim(p, m))
    roads = [qcar.roads.iso8608("C", speed=10.0, duration=spec.duration, seed=1),
             qcar.roads.bump(0.05, 0.5, speed=10.0, t_start=0.5, duration=3.0)]
    for road in roads:
        t_end = math.floor(min(spec.duration, road.duration) / 1e-3 + 1e-9) * 1e-3
        pas = qcar.simulate(p, m, road=road, controller="passive", t_end=t_end)
        act = qcar.simulate(p, m, road=road, controller=f"velocity:{R:g}", t_end=t_end)
        short = road.name.split(" ")[0]
        for res, label in ((pas, "passive"), (act, f"R = {R:g}")):
            step.rows.append(dict(case=f"{short:<10} {label}", **res.metrics()))
        fig = spec.out / f"fig8_{short.replace(':', '_')}.png"
        plot_passive_vs_active(pas, act, fig, title=f"z_C(t), m_C = {m:g} kg, {road.name} (paper Fig. 8 style)")
        step.figures.append(fig)
        if on_figure is not None:
            on_figure(fig)
    return step


@dataclass(frozen=True)
class DemoKey:
    """The demo's own signing key, in the output directory: the rig trusts it for this run only."""

    private: Path
    public: Path


def demo_key(spec: DemoSpec) -> DemoKey:
    """A fresh key pair demo-key.key / demo-key.pub in the output directory."""
    from qcar import certificate

    key = DemoKey(spec.out / "demo-key.key", spec.out / "demo-key.pub")
    key.private.unlink(missing_ok=True)
    key.public.unlink(missing_ok=True)
    certificate.keygen(key.private, key.public)
    return key


def certify_gain(spec: DemoSpec, key: DemoKey) -> tuple[Path, dict]:
    """The certificate of the gain over the rig's payload range with qcar certify's defaults
    (reduced LFR, the paper's input weight, the friction screening: what the default gate
    requires), CERT_FREQS frequencies: (its path, its result claims with the mass range)."""
    from qcar import certificate
    from qcar.plant.run import SafetyLimits
    from qcar.uncertainty import UncertaintySpec

    p = spec.params
    unc = UncertaintySpec(m_range=(float(p.payload.m_min), float(p.payload.m_max)), friction=True)
    cert = certificate.certify(p, spec.rig_source, spec.gain, unc, 1e-3, CERT_FREQS, SafetyLimits(),
                               certificate.load_private_key(key.private))
    path = spec.out / "certificate.json"
    certificate.save(cert, path)
    return path, dict(cert["claims"]["result"], mass_range=list(unc.m_range))


def gated_hil(spec: DemoSpec, controller: str, certificate: Path, key: DemoKey, log_dir: Path):
    """HIL_SECONDS of ``controller`` at spec.mass on ISO 8608 C, over CAN, through the gate with the
    demo key: (the session, its summary, the exit code of how it ended)."""
    from qcar.hil import EXIT_CODES, HilRun, build_session

    if (log_dir / "summary.json").is_file() and not (log_dir / "run.lock").exists():
        shutil.rmtree(log_dir)  # the previous demo's HIL run: a run needs a fresh log directory
    run = HilRun(controller=controller, log_dir=log_dir, rig_path=spec.rig_path, mass=spec.mass, road="iso8608:C",
                 duration=HIL_SECONDS, certificate=str(certificate), trust=(str(key.public),))
    session = build_session(run)
    summary = session.run()
    return session, summary, EXIT_CODES.get(summary["ended"], 1)


@dataclass
class DesignStep:
    result: object          # qcar.synthesis.design.SynthResult
    path: Path              # the controller file written
    spec: object            # the UncertaintySpec it was designed for
    seconds: float


def synthesise_demo(spec: DemoSpec) -> DesignStep:
    """One H-infinity K step over the rig's payload range with DESIGN_UNCERTAINTY, written as
    mu_demo.toml."""
    from qcar.synthesis import load_weights
    from qcar.synthesis.design import export, synthesise
    from qcar.uncertainty import UncertaintySpec

    p = spec.params
    unc = UncertaintySpec(m_range=(float(p.payload.m_min), float(p.payload.m_max)),
                          eta_c=DESIGN_UNCERTAINTY["param_unc"], eta_d=DESIGN_UNCERTAINTY["param_unc"],
                          input_unc=DESIGN_UNCERTAINTY["input_unc"])
    weights = load_weights()  # rig/weights.toml, packaged or in the checkout
    t0 = time.perf_counter()
    r = synthesise(p, unc, weights, method="hinf", check=False)
    path = spec.out / "mu_demo.toml"
    export(r, path, unc, weights, unc.lfr)
    return DesignStep(r, path, unc, time.perf_counter() - t0)


def certify_design(spec: DemoSpec, design: DesignStep, key: DemoKey) -> tuple[Path, dict, float]:
    """The exported controller's robust-stability certificate on the sampled-data loop over the
    design's uncertainty and the friction screening (what the default gate requires; the one H∞
    step is designed friction-free): (its path, its result claims, seconds)."""
    import qcar
    from qcar import certificate
    from qcar.plant.run import SafetyLimits

    t0 = time.perf_counter()
    ctrl = qcar.controllers.DiscreteStateSpace.from_toml(design.path)
    cert = certificate.certify(spec.params, spec.rig_source, ctrl, design.spec.replace(friction=True), 1e-3,
                               CERT_FREQS, SafetyLimits(),
                               certificate.load_private_key(key.private))
    path = spec.out / "certificate_mu_demo.json"
    certificate.save(cert, path)
    return path, cert["claims"]["result"], time.perf_counter() - t0


def compare_design(spec: DemoSpec, design: DesignStep):
    """passive, velocity:-3000 and the design at 45, 85 and 125 kg on ISO 8608 C, seed 1:
    (the qcar.compare.Comparison, seconds)."""
    from qcar.compare import compare

    t0 = time.perf_counter()
    cmp = compare(spec.params, ["passive", "velocity:-3000", str(design.path)], [45.0, 85.0, 125.0], ["iso8608:C"],
                  seeds=(1,), duration=spec.duration, keep_signals=False)
    return cmp, time.perf_counter() - t0

"""The options several verbs share, each defined, parsed and validated here once: the rig, the
payload (one syntax: a mass, a list or a range), the uncertainty, the seeds, the sizes.

A verb adds them with the ``add_*`` functions and turns the parsed values into library objects
with the others (``load_rig``, ``masses``, ``mass_range``, ``uncertainty_spec``, ...), which raise
UsageError naming the option, the value and what is allowed.
"""
from __future__ import annotations

import math

from qcar.cli.main import UsageError
from qcar.cli.plausible import unit_hint

__all__ = ["add_rig", "load_rig", "add_masses", "masses", "add_mass_range", "mass_range", "mass_value",
           "add_uncertainty", "uncertainty_spec", "add_mu_analysis", "level", "add_road_seed", "add_noise_seed", "add_road_seeds",
           "road_seeds", "add_threads", "check_threads", "check_duration", "check_freqs", "add_safety_limits",
           "safety_limits", "road", "check_controller_order", "MAX_MASSES",
           "MAX_CONTROLLER_ORDER", "MAX_DURATION", "MAX_FREQS"]

MAX_MASSES = 1000       # masses one command may expand to (a range is a list, not a stream)
MAX_DURATION = 3600.0   # simulated seconds one command may ask for [s]
MAX_FREQS = 5000        # each frequency costs a mussv run (~0.1 s): 5000 is already minutes
MAX_CONTROLLER_ORDER = 200   # the mu analysis solves the closed loop at every frequency: O(n^3) each
DEFAULT_STEP = 10.0     # [kg] of a range lo:hi without a step

MASS_FORMS = "a number, a list 45,85,125 or a range 45:125[:step] (kg)"


# ---- the rig ------------------------------------------------------------------------------------
def add_rig(parser) -> None:
    parser.add_argument("--rig", metavar="TOML", help="rig parameter file (default: the paper's rig)")


def load_rig(path):
    """The rig of ``--rig`` (None: the paper's rig, qcar.Params.testrig())."""
    import qcar

    if path is None:
        return qcar.Params.testrig()
    try:
        return qcar.Params.from_toml(path)
    except (OSError, ValueError) as exc:
        text = str(exc)   # (a message that starts with the file's name gets the option in front of it)
        raise UsageError(f"--rig {text}" if text.startswith(f"{path}: ") else f"--rig {path!r}: {text}") from None


# ---- the payload: one syntax ---------------------------------------------------------------------
def _mass_parts(text: str, option: str) -> tuple[list[float], bool]:
    """'45' or '45,85,125' (a list) or '45:125[:step]' (a range) -> (numbers, is_range)."""
    is_range = ":" in text
    try:
        parts = [float(x) for x in text.split(":" if is_range else ",")]
    except ValueError:
        raise UsageError(f"{option} {text!r}: use {MASS_FORMS}") from None
    if not all(math.isfinite(v) for v in parts):
        raise UsageError(f"{option} {text!r}: masses and steps must be finite kg")
    return parts, is_range


def masses(text: str, option: str = "--mass") -> list[float]:
    """Every form: '45', '45,85,125', '45:125' (step 10) or '45:125:20' -> masses [kg]."""
    parts, is_range = _mass_parts(text, option)
    if is_range:
        if len(parts) not in (2, 3):
            raise UsageError(f"{option} {text!r}: a range is lo:hi or lo:hi:step (kg)")
        lo, hi = parts[0], parts[1]
        step = parts[2] if len(parts) == 3 else DEFAULT_STEP
        if not (step > 0 and hi >= lo):
            raise UsageError(f"{option} {text!r}: need lo <= hi and a step > 0 (e.g. 45:125:10)")
        if (hi - lo) / step >= MAX_MASSES:
            raise UsageError(f"{option} {text!r}: {(hi - lo) / step + 1:.3g} masses; the limit is {MAX_MASSES} "
                             "(use a larger step)")
        n = int(math.floor((hi - lo) / step + 1e-9))
        values = [lo + i * step for i in range(n + 1)]
        if values[-1] < hi - 1e-9:
            values.append(hi)
    else:
        values = parts
        if len(values) > MAX_MASSES:
            raise UsageError(f"{option}: {len(values)} masses; the limit is {MAX_MASSES}")
    for v in values:
        if not v > 0:
            raise UsageError(f"{option} {text!r}: masses must be positive, finite kg")
    return values


def mass_value(text: str) -> float:
    """One mass [kg] (an argparse type: the single-number form of the mass syntax)."""
    import argparse

    try:
        parts, is_range = _mass_parts(text, "--mass")
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if is_range or len(parts) != 1:
        raise argparse.ArgumentTypeError(f"--mass {text!r}: one mass in kg (e.g. 45)")
    return parts[0]


def _range(text: str, option: str) -> tuple[float, float]:
    """The range form 'LO:HI' [kg] as numbers (the syntax only; the spec checks the values)."""
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"{option} {text!r}: use LO:HI in kg, e.g. 45:125") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise UsageError(f"{option} {text!r}: masses must be finite")
    return lo, hi


def mass_range(text: str | None, p, option: str = "--mass") -> tuple[float, float]:
    """The range form 'LO:HI' [kg] (None: the rig's payload.m_min:m_max), LO < HI, inside the
    rig's payload range (checked by UncertaintySpec, the one place that knows it)."""
    from qcar.uncertainty import UncertaintyError, UncertaintySpec

    if text is None:
        return float(p.payload.m_min), float(p.payload.m_max)
    lo, hi = _range(text, option)
    try:
        UncertaintySpec(m_range=(lo, hi)).check(p)
    except UncertaintyError as exc:
        raise UsageError(f"{option} {text!r}: {exc.reason}") from None
    return lo, hi


def add_masses(parser, default: str, help: str) -> None:
    parser.add_argument("--mass", default=default, metavar="KG", help=help)


def add_mass_range(parser) -> None:
    parser.add_argument("--mass", default=None, metavar="LO:HI",
                        help="payload range [kg] (default: the rig's payload.m_min:m_max)")


# ---- the uncertainty -------------------------------------------------------------------------------
_OPTION = {"eta_c": "--param-unc", "eta_d": "--param-unc", "input_unc": "--input-unc", "lfr": "--lfr",
           "order": "--order"}


def add_uncertainty(parser, param_unc: float = 0.0, input_unc: float = 0.05, lfr: bool = True) -> None:
    """--param-unc, --input-unc and (``lfr``) --lfr, --order: what UncertaintySpec holds."""
    parser.add_argument("--param-unc", type=float, default=param_unc, metavar="ETA",
                        help=f"relative spring and damper uncertainty eta_c = eta_d (0.4 = 40 %%; default {param_unc:g})")
    paper = "0.05: the paper's (s+20)/(s+400); 0: off"
    default = f"default {paper}" if input_unc == 0.05 else f"default {input_unc:g}; {paper}"
    parser.add_argument("--input-unc", type=float, default=input_unc, metavar="LEVEL",
                        help=f"low-frequency actuator input uncertainty, weight (s + 400 LEVEL)/(s + 400) ({default})")
    if lfr:
        parser.add_argument("--lfr", choices=("paper", "reduced"), default="reduced",
                            help="trim-point LFR: the paper's entry-by-entry one or the reduced one (default)")
        parser.add_argument("--order", type=int, default=2, metavar="N", help="rational fit order of the paper LFR, 0..2 (2)")


def uncertainty_spec(args, p, m_range: tuple | None = None, with_lfr: bool = True):
    """The UncertaintySpec of --mass (or ``m_range``), --param-unc, --input-unc and (``with_lfr``)
    --lfr, --order, checked against the rig by the spec; its errors name the option."""
    from qcar.uncertainty import UncertaintyError, UncertaintySpec

    if m_range is None:   # the syntax here, the values in the spec's check below (once)
        m_range = (float(p.payload.m_min), float(p.payload.m_max)) if args.mass is None else _range(args.mass, "--mass")
    kw = {k: getattr(args, k) for k in ("lfr", "order")} if with_lfr else {}
    choice = getattr(args, "friction", "off")
    friction = choice != "off"
    if friction and p.friction.model == "none":
        raise UsageError(f"--friction {choice}: the rig {p.source} has friction.model = 'none'; use --friction off")
    test = "zames-falb-covered" if choice == "absstab" else "none"
    spec = UncertaintySpec(m_range=m_range, eta_c=args.param_unc, eta_d=args.param_unc,
                           input_unc=args.input_unc, friction=friction, friction_test=test, **kw)
    try:
        return spec.check(p)
    except UncertaintyError as exc:
        option = _OPTION.get(exc.field, "--mass")
        shown = args.mass if option == "--mass" else exc.value
        hint = unit_hint(exc.value) if option in ("--param-unc", "--input-unc") else ""
        raise UsageError(f"{option} {shown!r}: {exc.reason}{hint}") from None


def add_mu_analysis(parser, freqs: int = 220) -> None:
    """The analysis options of qcar mu and qcar certify: the payload range, the uncertainty, the
    frequency grid and the rig."""
    add_mass_range(parser)
    add_uncertainty(parser)
    parser.add_argument("--friction", choices=("on", "screening", "absstab", "off"), default="on",
                        help="the strut friction's model: screening (= on, the default): an added strut damping "
                             "0..D_max N s/m with the describing function's error disc, and the locked strut; "
                             "absstab: the screening and the absolute-stability test of the Coulomb friction "
                             "(a FIR Zames-Falb multiplier by LMI at the middle mass, its frequency condition proved over the "
                             "whole range, strut band and input uncertainty; velocity feedback only; minutes); "
                             "off: the seed paper's friction-free model")
    parser.add_argument("--freqs", type=int, default=freqs, metavar="N",
                        help=f"log-spaced frequencies 1..3000 rad/s (refined around peaks; {freqs})")
    add_rig(parser)


def level(name: str, value: float) -> float:
    """An uncertainty level in [0, 1) (for options that are not part of an UncertaintySpec)."""
    if not (math.isfinite(value) and 0 <= value < 1):
        raise UsageError(f"{name} {value!r}: must be in [0, 1){unit_hint(value)}")
    return value


# ---- seeds -------------------------------------------------------------------------------------------
def add_road_seed(parser, aliases: tuple = ()) -> None:
    parser.add_argument("--seed", *aliases, dest="road_seed", type=int, default=1, metavar="N",
                        help="road seed (1)")


def add_noise_seed(parser) -> None:
    parser.add_argument("--noise-seed", dest="noise_seed", type=int, default=0, metavar="N",
                        help="sensor-noise seed (0)")


def add_road_seeds(parser) -> None:
    parser.add_argument("--seeds", "--seed", dest="road_seeds", default="1,2,3", metavar="LIST",
                        help="road seeds of the random roads (1,2,3)")


def road_seeds(text: str) -> list[int]:
    """'1,2,3' -> [1, 2, 3]: seeds are integers >= 0."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise UsageError(f"--seeds {text!r}: use a comma-separated list of integers, e.g. 1,2,3") from None
    if any(s < 0 for s in seeds):
        raise UsageError(f"--seeds {text!r}: seeds must be >= 0")
    return seeds


# ---- sizes -------------------------------------------------------------------------------------------
def add_threads(parser) -> None:
    parser.add_argument("--threads", type=int, default=None, metavar="N", help="batch threads (all cores)")


def check_threads(value):
    if value is not None and not 1 <= value <= 1024:
        raise UsageError(f"--threads {value}: must be in 1..1024 (leave it out for all cores)")
    return value


def check_duration(value, option: str = "--duration", hi: float = MAX_DURATION) -> float:
    """A simulated time [s] in (0, hi]: refused before anything is allocated or written."""
    if not (math.isfinite(value) and 0 < value <= hi):
        raise UsageError(f"{option} {value!r}: must be a positive number of seconds, at most {hi:g} s")
    return value


def check_controller_order(ctrls, option: str = "--controller", hi: int = MAX_CONTROLLER_ORDER) -> None:
    """A state-space controller's order (its states) within what an analysis can afford."""
    for c in ctrls:
        A = getattr(c, "A", None)
        n = 0 if A is None else A.shape[0]
        if n > hi:
            raise UsageError(f"{option} {c.spec}: order {n} (states); the analysis takes controllers of order at "
                             f"most {hi}: reduce it first (qcar synth --order N)")


def check_freqs(value: int, hi: int = MAX_FREQS, lo: int = 20) -> int:
    if not lo <= value <= hi:
        raise UsageError(f"--freqs {value}: need at least {lo} frequencies and at most {hi}")
    return value


# ---- the drive's safety limits (qcar certify records them, qcar hil runs under them) ------------
def add_safety_limits(parser, same_as_hil: bool = False) -> None:
    a = parser.add_argument
    if same_as_hil:
        a("--watchdog-cycles", type=int, default=5, metavar="N", help="as qcar hil (5)")
        a("--sensor-loss-cycles", type=int, default=5, metavar="N", help="as qcar hil (5)")
        a("--ramp-rate", type=float, default=None, metavar="N/S", help="as qcar hil (the rig's actuator rate_max)")
        return
    a("--watchdog-cycles", type=int, default=5, metavar="N",
      help="drive faults after N SYNCs without a valid command (5)")
    a("--sensor-loss-cycles", type=int, default=5, metavar="N",
      help="controller faults after N sensor frames lost in a row (5)")
    a("--ramp-rate", type=float, default=None, metavar="N/S",
      help="quick-stop / fault ramp of the force [N/s] (the rig's actuator rate_max)")


def safety_limits(args):
    from qcar.plant.run import SafetyLimits

    try:
        return SafetyLimits(args.watchdog_cycles, args.sensor_loss_cycles, args.ramp_rate)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


# ---- roads ----------------------------------------------------------------------------------------
def road(spec: str, **kw):
    """The road of one ``--road`` spec (qcar.roads.parse_road_spec); its errors name --road."""
    import qcar

    try:
        return qcar.roads.parse_road_spec(spec, **kw)
    except qcar.roads.RoadError as exc:
        text = str(exc)
        raise UsageError(text if text.startswith("--road") else f"--road: {text}") from None

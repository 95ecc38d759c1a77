"""What is uncertain in the rig's model and by how much: the one validated description.

``UncertaintySpec`` is what qcar mu, certify, synth, the campaigns and the certificate's claims
say about the uncertainty; it converts to and from ``claims.uncertainty`` and is the only place
that checks it (against the rig with :meth:`UncertaintySpec.check`).

Conventions (seed paper Section 5): delta_TP(m) = (m - m_mean) / ((m_max - m_min)/2) (eq. 18)
maps the payload range onto [-1, 1]; the strut rates are c_C0 = c_bar (1 + eta_c delta_c),
d_C0 = d_bar (1 + eta_d delta_d) (eq. 15).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from qcar.plant.params import Params, ParamsError

__all__ = ["UncertaintySpec", "UncertaintyError", "delta_tp", "mass_of", "mean_rates", "LFR_KINDS",
           "FIT_POINTS", "MAX_ORDER", "TP", "DC", "DD", "DACT", "FR", "FRD", "FRICTION_CLAIMS", "FRICTION_TESTS"]

TP, DC, DD, DACT, FR = "delta_TP", "delta_c", "delta_d", "Delta_act", "delta_f"   # the atoms' names
FRD = "Delta_f"    # the friction screening's describing-function error (a dynamic atom)
# claims.uncertainty.friction: the friction model by name (a certificate without the entry: "none")
FRICTION_CLAIMS = {False: "none", True: "strut-damping-df-disc"}
# the friction tests besides the screening: none, or the absolute-stability test of the Coulomb part
# with FIR Zames-Falb multipliers, gridded at masses of the range (qcar.uncertainty.friction_absstab)
# or proved over the whole range with the strut band and the input uncertainty
# (qcar.uncertainty.friction_cover); in the claims the test's name follows the model's after a "+"
FRICTION_TESTS = ("none", "zames-falb", "zames-falb-covered")
_TEST_CLAIMS = {"zames-falb": "zames-falb-gridded", "zames-falb-covered": "zames-falb-covered"}
LFR_KINDS = ("paper", "reduced")
FIT_POINTS = 5                     # the paper LFR's trim points (eq. 19)
MAX_ORDER = (FIT_POINTS - 1) // 2  # a rational fit of order n has 2 n + 1 coefficients


class UncertaintyError(ParamsError):
    """An uncertainty description qcar cannot use. ``field`` names the spec's field, ``reason``
    says what is allowed (a command line puts its own option name in front of it)."""

    def __init__(self, field: str, value, reason: str, message: str | None = None):
        self.field, self.value, self.reason = field, value, reason
        super().__init__(message or f"{field} = {value!r}: {reason}")


@dataclass(frozen=True)
class UncertaintySpec:
    """What is uncertain and by how much.

    m_range: payload range [kg] mapped onto delta_TP in [-1, 1].
    eta_c, eta_d: relative spring/damper uncertainty (eq. 15; 0.4 = 40 %).
    input_unc: low-frequency level of the actuator input uncertainty (eq. 16): the weight is
        g(s) = (s + 400 input_unc) / (s + 400), i.e. the paper's (s+20)/(s+400) at 0.05,
        always 100 % at high frequency; 0 switches the input uncertainty off.
    c_bar, d_bar: mean strut rates [N/m], [N s/m] (None: the configured linear rates);
        a callable m_C -> value makes them mass dependent.
    lfr: the trim-point LFR, "reduced" (shared rows, Ho-Kalman reduced) or "paper" (eq. 20).
    order: the rational fit order of the paper LFR: its FIT_POINTS trim points determine
        2 order + 1 coefficients, so 0..MAX_ORDER (the reduced LFR chooses its own).
    friction: the strut friction's screening model (qcar.uncertainty.friction: an added strut
        damping in [0, D_max] as the real atom delta_f, and the locked strut as its own mode);
        False: the friction-free model of the seed paper. The library's default is the paper's
        model; the command line's mu and certify default to the screening model.
    friction_test: "none", "zames-falb" or "zames-falb-covered": with the screening, also the
        absolute-stability test of the strut's Coulomb friction (velocity feedback only), gridded
        at TEST_MASSES masses of the range (qcar.uncertainty.friction_absstab) or proved over the
        whole range with the strut band and the input uncertainty (qcar.uncertainty.friction_cover)."""

    m_range: tuple = (45.0, 125.0)
    eta_c: float = 0.0
    eta_d: float = 0.0
    input_unc: float = 0.05
    c_bar: object = None
    d_bar: object = None
    lfr: str = "reduced"
    order: int = 2
    friction: bool = False
    friction_test: str = "none"

    def validate(self) -> "UncertaintySpec":
        """Every field checked without the rig; UncertaintyError naming the first bad one."""
        try:
            lo, hi = (float(v) for v in self.m_range)
        except (TypeError, ValueError):
            raise UncertaintyError("m_range", self.m_range, "must be (lo, hi) in kg") from None
        if not lo < hi:
            raise UncertaintyError("m_range", self.m_range, "the range is reversed or empty; need LO < HI",
                                   f"mass range {lo:g}:{hi:g} kg: the range is reversed or empty; need lo < hi")
        for name in ("eta_c", "eta_d", "input_unc"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 0 <= v < 1):
                raise UncertaintyError(name, v, "must be in [0, 1)", f"{name} = {v!r}: must be a number in [0, 1)")
        if self.lfr not in LFR_KINDS:
            raise UncertaintyError("lfr", self.lfr, f"allowed are {', '.join(LFR_KINDS)}",
                                   f"lfr kind {self.lfr!r}: allowed are {', '.join(LFR_KINDS)}")
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 0 <= self.order <= MAX_ORDER:
            raise UncertaintyError("order", self.order,
                                   f"the paper LFR's {FIT_POINTS} trim points determine a rational fit of order "
                                   f"{', '.join(str(n) for n in range(MAX_ORDER))} or {MAX_ORDER}")
        if not isinstance(self.friction, bool):
            raise UncertaintyError("friction", self.friction, "must be true or false (the screening model on or off)")
        if self.friction_test not in FRICTION_TESTS:
            raise UncertaintyError("friction_test", self.friction_test, f"allowed are {', '.join(FRICTION_TESTS)}")
        if self.friction_test != "none" and not self.friction:
            raise UncertaintyError("friction_test", self.friction_test, "needs the friction screening (friction = "
                                   "true): the test adds the switching between stick and slip to it")
        return self

    def check(self, p: Params) -> "UncertaintySpec":
        """:meth:`validate`, and the mass range inside the rig's payload range."""
        self.validate()
        lo, hi = (float(v) for v in self.m_range)
        pl = p.payload
        if not (pl.m_min <= lo and hi <= pl.m_max):
            raise UncertaintyError(
                "m_range", self.m_range,
                f"outside the rig's payload range payload.m_min:m_max = {pl.m_min:g}:{pl.m_max:g} kg",
                f"mass range {lo:g}:{hi:g} kg: need payload.m_min = {pl.m_min:g} <= lo < hi <= "
                f"payload.m_max = {pl.m_max:g} kg")
        return self

    def replace(self, **changes) -> "UncertaintySpec":
        return dataclasses.replace(self, **changes)

    def with_lfr(self, kind: str | None = None, order: int | None = None) -> "UncertaintySpec":
        """This spec with another LFR kind and/or order (None: keep this one's)."""
        changes = {k: v for k, v in (("lfr", kind), ("order", order)) if v is not None}
        return self.replace(**changes).validate() if changes else self

    # ---- the certificate's claims.uncertainty ------------------------------------------------
    def to_claims(self) -> dict:
        """claims.uncertainty: mass_range, param_unc (eta_c = eta_d), input_unc, lfr, order, friction
        (the model's name, FRICTION_CLAIMS)."""
        self.validate()
        if self.eta_c != self.eta_d or self.c_bar is not None or self.d_bar is not None:
            raise UncertaintyError("eta_d", self.eta_d, "a certificate records one strut uncertainty "
                                   "(eta_c = eta_d) around the configured rates")
        return {"mass_range": [float(m) for m in self.m_range], "param_unc": float(self.eta_c),
                "input_unc": float(self.input_unc), "lfr": self.lfr, "order": int(self.order),
                "friction": self.friction_name()}

    def friction_name(self) -> str:
        """The friction model and test by name (claims.uncertainty.friction): FRICTION_CLAIMS's,
        with "+zames-falb-gridded" or "+zames-falb-covered" when the absolute-stability test is on."""
        base = FRICTION_CLAIMS[self.friction]
        return base if self.friction_test == "none" else f"{base}+{_TEST_CLAIMS[self.friction_test]}"

    @classmethod
    def from_claims(cls, claims: dict) -> "UncertaintySpec":
        """The spec of claims.uncertainty (validated); without a friction entry (certificates made
        before the screening model) the friction-free model."""
        name = claims.get("friction", FRICTION_CLAIMS[False])
        models = {FRICTION_CLAIMS[f]: (f, "none") for f in (False, True)}
        models.update({f"{FRICTION_CLAIMS[True]}+{v}": (True, k) for k, v in _TEST_CLAIMS.items()})
        if name not in models:
            raise UncertaintyError("friction", name, f"allowed are {', '.join(models)}")
        friction, test = models[name]
        return cls(m_range=tuple(float(m) for m in claims["mass_range"]), eta_c=claims["param_unc"],
                   eta_d=claims["param_unc"], input_unc=claims["input_unc"], lfr=claims["lfr"],
                   order=claims["order"], friction=friction, friction_test=test).validate()


def delta_tp(spec: UncertaintySpec, m_C):
    """Eq. (18): the trim-point variable of mass m_C [kg]."""
    lo, hi = spec.m_range
    return (np.asarray(m_C, float) - (lo + hi) / 2) / ((hi - lo) / 2)


def mass_of(spec: UncertaintySpec, d):
    """Inverse of eq. (18) [kg]."""
    lo, hi = spec.m_range
    return (lo + hi) / 2 + np.asarray(d, float) * (hi - lo) / 2


def _rate(v, default, m):
    if v is None:
        return default
    return float(v(m)) if callable(v) else float(v)


def mean_rates(p: Params, spec: UncertaintySpec, m_C: float, J) -> tuple[float, float]:
    """Mean spring and damper rates of eq. (15) at m_C [N/m], [N s/m]; the damper's default is the
    Jacobian J's linearised rate (configured damper + linearised friction)."""
    return _rate(spec.c_bar, p.spring.c, m_C), _rate(spec.d_bar, J.d_C0, m_C)

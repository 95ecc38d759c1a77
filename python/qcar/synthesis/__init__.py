"""Robust controller synthesis (the paper's Section 6, Fig. 7a): performance weights as data,
the rig's weighted generalised plant, the H-infinity K step, D-K iteration, order reduction,
discretisation and export.  Uses qcar.robust; qcar.robust never uses it.

    weights.py   rig/weights.toml: makeweight shapes, validation
    hinf.py      K step: SLICOT SB10FD inside a gamma bisection, AB13DD norms
    dk.py        D step (mussv scalings, stable minimum-phase fits) and the D-K loop
    rig.py       the rig's generalised plant [w; d; u] -> [z; e; y] from qcar.uncertainty
"""
from .dk import DKResult, dk_iteration, fit_magnitude
from .hinf import HinfResult, SynthesisError, hinf_norm, hinf_synthesis, lower_lft
from .weights import Weight, Weights, load_weights, makeweight

__all__ = ["DKResult", "dk_iteration", "fit_magnitude", "HinfResult", "SynthesisError", "hinf_norm",
           "hinf_synthesis", "lower_lft", "Weight", "Weights", "load_weights", "makeweight"]

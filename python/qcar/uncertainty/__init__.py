"""The rig's uncertain model across the payload range (seed paper Sections 5-6).

Flow, one module per step (imports point down this list):

    spec      UncertaintySpec: what is uncertain and by how much, validated once; to and from
              a certificate's claims
    trimfit   jacobian() at trim points -> TrimData (alpha, beta per system-matrix entry vs
              delta_TP) -> rational/polynomial fits (eq. 19) with a fit-error report
    friction  the strut friction's screening model: an added strut damping as the real atom
              delta_f (bilinear map onto [0, D_max]) and the locked strut as its own mode
    lfr       the plant LFR: the paper's entry-by-entry one (eq. 20) or the reduced one (shared
              rows, Ho-Kalman order reduction of the delta_TP part); uncertain_model()
    loops     actuator LFR (eq. 16) -> sensors and the digital loop -> controller by lower LFT
              (eq. 21) -> robust stability (Fig. 7c) / robust performance (Fig. 7b) set-ups; the
              sampled-data loop of any discrete controller; the frequency grids
    analysis  robust-stability analyses as library calls (analyse_gain, analyse_controller,
              gridded_analysis) with the worst case in engineering units
    fitplot   one entry's fit drawn as the paper's Fig. 5

All uncertain atoms are normalised real scalars in [-1, 1] (ureal with nominal 0) or a 1x1
ultidyn for the actuator input, as qcar.robust objects.
"""
from .analysis import (
                       SAMPLED_DATA_LOOP_TEXT,
                       WORST_UNITS,
                       MuAnalysis,
                       analyse,
                       analyse_controller,
                       analyse_gain,
                       check_friction_test,
                       friction_problems,
                       gridded_analysis,
                       mu_analysis,
                       worst_parameters,
)
from .friction import (
                       DF_ERROR,
                       FRICTION_CHECK_MASSES,
                       FRICTION_MODEL,
                       FrictionMap,
                       LockedMode,
                       friction_map,
                       locked_mode,
                       locked_strut,
                       with_friction,
)
from .lfr import WELL_POSED_RADIUS, PlantLFR, paper_lfr, plant_lfr, point_lfr, reduced_lfr, uncertain_model
from .loops import (
                       DEFAULT_OMEGA,
                       OMEGA_RANGE,
                       SENSOR_OF,
                       actuator_lfr,
                       closed_loop,
                       continuous_omega,
                       controller_inputs,
                       controller_plant,
                       controller_ss,
                       controller_system,
                       discrete_closed_loop,
                       discrete_omega,
                       exact_discrete_loop,
                       input_weight,
                       input_weight_tf,
                       open_loop,
                       rp_setup,
                       rs_setup,
                       sensed_plant,
                       zoh,
)
from .spec import (
                       DACT,
                       DC,
                       DD,
                       FIT_POINTS,
                       FR,
                       FRD,
                       FRICTION_CLAIMS,
                       FRICTION_TESTS,
                       LFR_KINDS,
                       MAX_ORDER,
                       TP,
                       UncertaintyError,
                       UncertaintySpec,
                       delta_tp,
                       mass_of,
                       mean_rates,
)
from .trimfit import EntryFit, TrimData, default_masses, fit_entries, fit_report, system_matrices, trim_data

__all__ = [
    "UncertaintySpec", "UncertaintyError", "delta_tp", "mass_of", "mean_rates", "LFR_KINDS", "FIT_POINTS",
    "MAX_ORDER", "TP", "DC", "DD", "DACT", "FR", "FRD", "FRICTION_CLAIMS", "FRICTION_TESTS",
    "FRICTION_MODEL", "FRICTION_CHECK_MASSES", "DF_ERROR", "FrictionMap", "friction_map", "with_friction", "locked_strut",
    "LockedMode", "locked_mode",
    "TrimData", "EntryFit", "system_matrices", "trim_data", "fit_entries", "fit_report", "default_masses",
    "PlantLFR", "paper_lfr", "reduced_lfr", "point_lfr", "plant_lfr", "uncertain_model", "WELL_POSED_RADIUS",
    "input_weight_tf", "input_weight", "actuator_lfr", "open_loop", "controller_system", "closed_loop", "rs_setup",
    "rp_setup", "SENSOR_OF", "controller_inputs", "controller_ss", "zoh", "sensed_plant", "controller_plant",
    "discrete_closed_loop", "exact_discrete_loop", "OMEGA_RANGE", "continuous_omega", "discrete_omega",
    "DEFAULT_OMEGA",
    "MuAnalysis", "worst_parameters", "analyse", "analyse_gain", "analyse_controller", "mu_analysis",
    "gridded_analysis", "WORST_UNITS", "SAMPLED_DATA_LOOP_TEXT", "check_friction_test", "friction_problems",
]

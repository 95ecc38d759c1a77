// The nonlinear quarter-car rig: right-hand side from Lagrange's equations with gravity.
//   q = [z_C, phi],  T = m_C/2 z_C'^2 + m_W/2 (l*^2 phi'^2 + 2 l* sin(phi) phi' z_C' + z_C'^2)
//   V = m_C g z_C + m_W g (z_C - l* cos phi)
//   Q = [F_R, sin(phi) (-l_A l_T F_S / l_S + l* F_R)]
// F_S (strut force, positive pushing the ends apart) = spring + damper + friction + actuator.
// F_R (tyre force on the wheel, upward) cannot pull when lift-off is enabled.
#pragma once
#include <Eigen/Core>
#include "qcar/kinematics.hpp"
#include "qcar/params.hpp"

namespace qcar {

// State layout. The friction slot holds the lagged static/Stribeck level (eq. 8) or the
// LuGre bristle deflection; it is unused (zero derivative) for the other models.
enum StateIndex {
  X_ZC = 0, X_ZC_DOT, X_PHI, X_PHI_DOT,   // mechanics
  X_FACT, X_FACT_DOT,                     // actuator second-order lag
  X_FRIC,                                 // friction internal state
  X_S_ACC, X_S_ACC_DOT, X_S_PHI, X_S_PHI_DOT, X_S_VEL, X_S_VEL_DOT,  // sensor lags
  N_STATES
};
using State = Eigen::Matrix<double, N_STATES, 1>;

struct Inputs {
  double z_R = 0.0;       // road height [m]
  double z_R_dot = 0.0;   // road vertical speed [m/s]
  double u_act = 0.0;     // actuator (lag) input: the delayed, force-limited command [N]
};

// Discrete modes, held constant over an integration step (fixed stepper) or between root
// events (CVODE): the right-hand side is smooth within a mode.
enum class FrictionMode { Slip = 0, Stick = 1 };
struct Mode {
  FrictionMode friction = FrictionMode::Slip;
  int slip_dir = 1;       // sign of the sliding direction used by the friction force
  bool contact = true;    // tyre touches the road
};

// Everything the right-hand side computes on the way; also the recorded signals. Declared once
// (fields.hpp), as X(name, doc): all doubles, left uninitialised (Model::forces sets every one).
#define QCAR_FORCES_FIELDS(X)                                                          \
  X(l_S, "strut length [m]")                                                           \
  X(l_S_dot, "strut extension rate [m/s]")                                             \
  X(F_R, "tyre force [N]")                                                             \
  X(tyre_compression, "z_R - z_W [m] (positive: compressed)")                          \
  X(F_spring, "spring force along the strut, pushing apart [N]")                       \
  X(F_damper, "damper force along the strut [N]")                                      \
  X(F_fric, "friction force along the strut [N]")                                      \
  X(F_act, "actuator force along the strut [N]")                                       \
  X(F_S, "total strut force [N]")                                                      \
  X(F_ext, "force the friction element must hold to keep the strut stuck [N]")         \
  X(z_C_ddot, "chassis acceleration [m/s^2]")                                          \
  X(phi_ddot, "arm angular acceleration [rad/s^2]")                                    \
  X(F_other, "spring + damper + actuator [N]")                                         \
  /* the accelerations are affine in the strut force: phi'' = a_phi + b_phi F_S, z_C'' = a_z + b_z F_S */ \
  X(a_phi, "phi'' at zero strut force [rad/s^2]")                                      \
  X(b_phi, "d phi'' / d F_S [rad/(s^2 N)]")                                            \
  X(a_z, "z_C'' at zero strut force [m/s^2]")                                          \
  X(b_z, "d z_C'' / d F_S [m/(s^2 N)]")

struct Forces {
#define QCAR_DECLARE_FORCE(name, doc) double name;
  QCAR_FORCES_FIELDS(QCAR_DECLARE_FORCE)
#undef QCAR_DECLARE_FORCE
};

struct Trim {
  double m_C, phi0, l_S0, F_S0, z_C0, F_R0, z_W0;
};

// The parameters as the right-hand side uses them: products and inverses it would otherwise form at
// every evaluation.
struct ModelConstants {
  double mW, grav, lt;                   // m_W, g, l*
  double l2, k2, negk;                   // l_A^2 + l_T^2, 2 l_A l_T, -l_A l_T
  double mWlt, mWltlt, mWg, mW2lt, negmWlt;  // m_W l*, m_W l* l*, m_W g, m_W m_W l*, (-m_W) l*
  double cW, dW;
  bool lift_off;
  const Characteristic* spring;          // the model's own (prepared) characteristics
  const Characteristic* damper;
  double free_length;
  FrictionModel fmodel;
  // dF = F_stat - F_coul; the inverses of constants the right-hand side divides by (a product is
  // several times cheaper than a quotient, and vectorises better)
  double F_coul, dF, inv_v_strib, T_strib, inv_T_strib, d_visc, eps_window, inv_tau_stick, sigma0, sigma1;
  double act_T, act_2dT, inv_act_TT, rate_max;  // T, 2 d T, 1 / (T T)
  double sens_T[N_SENSORS], sens_2dT[N_SENSORS], inv_sens_TT[N_SENSORS];
  double mC, mCW, mCg, inv_mCW;          // this model's m_C, m_C + m_W, m_C g, 1 / (m_C + m_W)
};

class Model {
 public:
  Model(const Params& p, double m_C);  // p must have a calibrated strut.free_length
  // The constants point into the model's own parameters: copies rebuild them.
  Model(const Model& o);
  Model& operator=(const Model&) = delete;

  const Params& params() const { return p_; }
  const ModelConstants& constants() const { return c_; }
  double m_C() const { return m_C_; }
  const Trim& trim() const { return trim_; }

  // Mode from the state (eq. 8 stick test with window eps; tyre contact from compression);
  // optionally also the forces in that mode (saves the stepper one evaluation).
  Mode select_mode(const State& x, const Inputs& u, Forces* out = nullptr) const;
  Forces forces(const State& x, const Inputs& u, const Mode& m) const;
  void rhs(const State& x, const Inputs& u, const Mode& m, State& dx) const;
  void rhs_from(const State& x, const Inputs& u, const Forces& f, State& dx) const;
  // Switching functions for CVODE: a sign change means the mode must be re-selected.
  static constexpr int N_ROOTS = 3;
  void switch_functions(const State& x, const Inputs& u, const Mode& m, double* g) const;
  // Direction each root must cross to count (+1 rising, -1 falling, 0 both).
  void root_directions(const Mode& m, int* dir) const;
  // The mode after CVODE found the roots marked in fired[] (nonzero). Each root implies its
  // transition; re-selecting from the state alone could keep the old mode when the root was
  // located a hair before the crossing, and CVODE would not report that crossing again.
  Mode after_roots(const State& x, const Inputs& u, const Mode& m, const int* fired) const;

  State trim_state() const;     // at rest at the trim point, sensors settled
  // Mechanical energy for conservation tests: kinetic + gravity + spring + tyre [J].
  double energy(const State& x, double z_R) const;
  // Sensor "true" signals before lag/delay/noise: [z_C_ddot, phi, z_C_dot].
  void sensor_inputs(const State& x, const Forces& f, double* y) const;

 private:
  void build_constants();
  Params p_;
  double m_C_;
  Trim trim_;
  ModelConstants c_;
};

// Static equilibrium (rest, no friction) for chassis mass m_C; throws std::invalid_argument
// when the strut cannot hold the payload inside the rig's arm-angle range.
Trim equilibrium(const Params& p, double m_C);
// Spring free length that puts the trim at arm angle phi_ref for mass m_ref.
double calibrate_free_length(const Params& p, double m_ref, double phi_ref);

}  // namespace qcar

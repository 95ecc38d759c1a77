// Integrators for the plant. Both hold the discrete mode (friction stick/slip, tyre contact)
// constant while they integrate, so the right-hand side they see is smooth:
//  - RK4Stepper: classic 4th-order Runge-Kutta at a fixed step, for the real-time/HIL path
//    (deterministic, no allocation per step); the mode is re-selected at every step start.
//  - CvodeStepper: SUNDIALS CVODE (BDF, adaptive) with root functions that find the exact
//    instant of stick/slip transitions and tyre lift-off/touch-down; the accurate reference.
#pragma once
#include <memory>
#include <string>

#include "qcar/plant.hpp"
#include "qcar/road.hpp"

namespace qcar {

inline Inputs inputs_at(const Road& road, double t, double u_act) {
  Inputs in;
  road.eval(t, in.z_R, in.z_R_dot);
  in.u_act = u_act;
  return in;
}

class RK4Stepper {
 public:
  RK4Stepper(const Model& model, const Road& road) : model_(model), road_(road) {}
  // One step of size h from t; returns the mode it used.
  Mode step(State& x, double t, double h, double u_act) const { return steps(x, t, 1, h, u_act); }
  // n steps of size h from t0 (step k from t0 + k h, n >= 1); returns the last one's mode. A step's
  // arm-angle sin and cos come from the previous step's by angle addition (plant_kernel.hpp), so n
  // steps at once are faster than n calls of step, and differ from them in rounding only.
  Mode steps(State& x, double t0, long n, double h, double u_act) const;

 private:
  const Model& model_;
  const Road& road_;
};

struct CvodeStats {
  long steps = 0, rhs_evals = 0, roots = 0, reinits = 0;
};

class CvodeStepper {
 public:
  CvodeStepper(const Model& model, const Road& road, double rtol, double atol);
  ~CvodeStepper();
  CvodeStepper(const CvodeStepper&) = delete;
  CvodeStepper& operator=(const CvodeStepper&) = delete;

  // Start (or restart after a discontinuity) at t from x; re-selects the mode.
  void reset(double t, const State& x, double u_act);
  // Integrate to t_out (exactly), handling mode switches; x is the state at t_out.
  // Throws std::runtime_error with CVODE's flag when the solver fails.
  void advance(double t_out, State& x);
  const Mode& mode() const { return mode_; }
  const CvodeStats& stats() const;

  // Used by the C callbacks.
  const Model& model() const { return model_; }
  const Road& road() const { return road_; }
  double u_act() const { return u_act_; }

 private:
  void restart(double t, const State& x, const Mode& mode);
  struct Impl;
  const Model& model_;
  const Road& road_;
  double u_act_ = 0.0;
  Mode mode_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qcar

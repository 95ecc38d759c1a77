// The fixed-step controller loop: sample time Ts, sensors sampled for tick k (after their
// lag and transport delay, with noise and quantisation), the command computed from them is
// set at tick k+1 (one-sample compute delay, zero-order hold) and reaches the actuator's lag
// after its transport delay. The plant is integrated between these instants exactly (the
// fixed stepper shortens its step to land on them). The same PlantLoop is the plant of the
// offline simulation and of the HIL plant node.
#pragma once
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "qcar/controllers.hpp"
#include "qcar/fields.hpp"
#include "qcar/plant.hpp"
#include "qcar/road.hpp"
#include "qcar/steppers.hpp"
#include "qcar/verdict.hpp"

namespace qcar {

enum class Solver { Fixed = 0, Cvode = 1 };

struct LoopOptions {
  double Ts = 1e-3;       // controller sample time [s]
  double dt = 1e-4;       // fixed-stepper step [s] (upper bound; steps are shortened to hit event instants)
  Solver solver = Solver::Fixed;
  double rtol = 1e-8, atol = 1e-8;  // CVODE tolerances (atol is scaled per state)
  uint64_t seed = 0;      // sensor noise
  // Deviation of [z_C, z_C_dot, phi, phi_dot] from the trim at t = 0 (a release test); the rig was
  // held there before t = 0, so the sensors start settled on it.
  std::array<double, 4> initial_offset{0.0, 0.0, 0.0, 0.0};
};

class PlantLoop {
 public:
  PlantLoop(const Params& p, double m_C, Road road, const LoopOptions& opt);
  ~PlantLoop();

  long k() const { return k_; }
  double t() const { return static_cast<double>(k_) * opt_.Ts; }
  // Measured sensor vector for the current tick.
  const SensorVector& sensors() const { return current_; }
  SensorVector trim_outputs() const;
  // Force set-point in force from t_k; integrates to t_{k+1} and samples the sensors on the way.
  void tick(double F_cmd);

  const State& state() const { return x_; }
  Forces forces(Mode* mode = nullptr) const;  // at the current instant, in the mode selected there
  // The road stays at its current height from now on (for the settling test after a run).
  void hold_road();
  // The road from now on (a co-simulation master hands it over one communication step at a
  // time); it must cover the next tick. CVODE restarts where the new road's height or speed
  // at t() jumps from the old one's (a difference of rounding, 1e-12 m or 1e-9 m/s, is none:
  // a C1 road handed over piece by piece then runs as in one piece).
  void set_road(Road road) {
    road_ = std::move(road);
    const Inputs in = inputs_at(road_, t(), in_.u_act);
    const bool jump = std::abs(in.z_R - in_.z_R) > 1e-12 || std::abs(in.z_R_dot - in_.z_R_dot) > 1e-9;
    in_ = in;
    if (jump && cvode_) cvode_->reset(t(), x_, in_.u_act);
  }
  const Inputs& inputs() const { return in_; }
  const Model& model() const { return model_; }
  const LoopOptions& options() const { return opt_; }
  bool ended() const { return ended_; }
  // Whether the road reaches t_{k+1}, where tick() integrates to (tick() throws otherwise).
  bool road_covers_next_tick() const {
    return static_cast<double>(k_ + 1) * opt_.Ts <= road_.t_end() + 1e-9 * opt_.Ts;
  }
  const std::string& reason() const { return reason_; }
  CvodeStats solver_stats() const;
  long fixed_steps() const { return fixed_steps_; }

 private:
  struct Event {
    double offset;      // in (0, Ts]
    bool actuator;      // the delayed command reaches the actuator here
    int sensors;        // bit j set: sensor j is sampled here
  };
  // tick() in stages, so that a batch can step several loops' fixed steppers at once (LaneGroup):
  // begin_tick, then for each segment s <= events_.size(): the state integrated from t_prev_ to
  // segment_end(s), then end_segment(s) (false: the run ended).
  friend class LaneGroup;
  void begin_tick(double F_cmd);
  void start_tick();
  double segment_end(size_t s) const;
  bool end_segment(size_t s);
  void apply_command(double t);
  // Fixed-stepper steps over [t0, t1]: false when the interval is empty.
  bool fixed_steps_for(double t0, double t1, long& n, double& h) const;
  void integrate(double t0, double t1);
  void sample_sensor(int j, double t, long for_tick);
  bool check_state(double t);
  double command_for_tick(long tick) const;

  Model model_;
  Road road_;
  LoopOptions opt_;
  State x_;
  Inputs in_;
  Mode mode_;
  long k_ = 0;
  double tk_ = 0.0, t_next_ = 0.0, t_prev_ = 0.0;  // the tick under way: t_k, t_{k+1}, last event
  long fixed_steps_ = 0;
  bool ended_ = false;
  std::string reason_;
  // Delay lines as ring buffers indexed by tick (no allocation while running).
  long act_delay_ticks_ = 0;
  double act_offset_ = 0.0;
  std::vector<double> cmd_ring_;
  std::array<long, N_SENSORS> sens_delay_ticks_{};
  std::array<std::vector<double>, N_SENSORS> sens_ring_;
  std::vector<Event> events_;
  SensorVector current_{};
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  std::unique_ptr<RK4Stepper> rk4_;
  std::unique_ptr<CvodeStepper> cvode_;
};

// What a run ends with, declared once (fields.hpp) as X(type, name, initial value, doc); a batch's
// table has one column per entry of QCAR_RUN_TABLE, in this order (then the rest as details).
// Metrics are over the whole run and are deviations from the trim.
#define QCAR_RUN_TABLE(X)                                                              \
  X(double, rms_acc, 0.0, "RMS chassis acceleration [m/s^2]")                          \
  X(double, rms_z_C, 0.0, "RMS chassis displacement [m]")                              \
  X(double, rms_travel, 0.0, "RMS suspension travel (strut length) [m]")               \
  X(double, rms_tyre, 0.0, "RMS dynamic tyre force [N]")                               \
  X(double, max_abs_F_act, 0.0, "largest actuator force [N]")                          \
  X(double, t_end, 0.0, "time reached [s]")                                            \
  X(bool, stable, true, "completed, and settled or decaying on the quiet road (when there was one)") \
  X(std::string, ended, "completed", "completed or diverged")                          \
  X(std::string, reason, "", "why a diverged run ended")                               \
  /* the verdict from the quiet road after the run (verdict.hpp; settle > 0) */        \
  X(std::string, verdict, "not judged",                                                \
    "settled, decaying, limit cycle, growing or diverged (not judged: no quiet road)") \
  X(double, decay_rate, 0.0, "decay rate of the chassis-speed envelope on the quiet road [1/s]") \
  X(double, cycle_amplitude, 0.0, "RMS chassis speed over the quiet road's second half [m/s]") \
  X(double, cycle_force, 0.0, "half the actuator force's peak-to-peak there [N]")      \
  X(double, cycle_frequency, 0.0, "the chassis speed's oscillation frequency there [Hz]")
#define QCAR_RUN_DETAILS(X)                                                            \
  X(double, max_abs_travel, 0.0, "largest suspension travel [m]")                      \
  X(double, t_quiet, 0.0, "quiet road run after t_end [s] (shorter than settle when the rig settled)") \
  X(long, fixed_steps, 0, "steps of the fixed stepper")                                \
  X(long, cvode_steps, 0, "CVODE steps")                                               \
  X(long, cvode_rhs_evals, 0, "CVODE right-hand side evaluations")                     \
  X(long, cvode_roots, 0, "CVODE root events (stick/slip, lift-off)")
#define QCAR_RUN_SUMMARY(X) QCAR_RUN_TABLE(X) QCAR_RUN_DETAILS(X)

// What simulate() records: the summary and the signals, one entry per recorded tick (t_0 .. t_N).
// settle > 0: after t_end the road is held still for up to settle seconds (the quiet road) and the
// closed loop runs on; the verdict and stable come from it (QuietJudge). The run stops early once
// the rig has settled.
struct SimRecord {
  QCAR_RUN_SUMMARY(QCAR_DECLARE_FIELD)
  std::vector<std::string> names;            // signal names
  std::vector<std::vector<double>> signals;  // same order as names
};

// The recorded signals' names, in SimRecord::signals' order.
const std::vector<std::string>& signal_names();

SimRecord simulate(const Params& p, double m_C, const Road& road, const Controller* controller, double t_end,
                   const LoopOptions& opt, int record_every = 1, double settle = 0.0);

// simulate() as a sequence of ticks, so that a batch can step several runs side by side: while
// !done(): before_tick(), loop().tick(command()) (or its stages), after_tick(); then finish().
// The constructor checks the arguments as simulate() does (std::invalid_argument).
class Run {
 public:
  Run(const Params& p, double m_C, const Road& road, const Controller* controller, double t_end,
      const LoopOptions& opt, int record_every, double settle);
  bool done() const { return phase_ == Phase::Done; }
  PlantLoop& loop() { return loop_; }
  void before_tick() { y_ = loop_.sensors(); }
  double command() const { return u_prev_; }  // force command for the next tick [N]
  void after_tick();
  SimRecord finish();  // the record, once done()

 private:
  enum class Phase { Main, Quiet, Done };
  void sample(bool store);
  void end_main();
  void start_quiet();
  void end_quiet();

  PlantLoop loop_;
  double l_Tstar_, settle_;
  long N_ = 0, every_ = 1, k_ = 0;
  bool keep_ = false;
  std::unique_ptr<Controller> ctrl_;
  SimRecord rec_;
  SensorVector y_{};
  double u_prev_ = 0.0;
  double s_acc_ = 0, s_tr_ = 0, s_ty_ = 0, s_z_ = 0;
  std::optional<QuietJudge> judge_;
  long n_quiet_ = 0, kq_ = 0;
  double t_quiet0_ = 0.0;
  Phase phase_ = Phase::Main;
};

}  // namespace qcar

#include "qcar/simulation.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace qcar {

namespace {
// Splits a delay into whole sample periods and a remainder in [0, Ts).
void split_delay(double delay, double Ts, long& ticks, double& rest) {
  ticks = static_cast<long>(std::floor(delay / Ts + 1e-9));
  rest = delay - static_cast<double>(ticks) * Ts;
  if (rest < 1e-9 * Ts) rest = 0.0;
}

std::string fmt(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

size_t ring_index(long tick, size_t size) { return static_cast<size_t>(tick % static_cast<long>(size)); }
}  // namespace

PlantLoop::PlantLoop(const Params& p, double m_C, Road road, const LoopOptions& opt)
    : model_(p, m_C), road_(std::move(road)), opt_(opt), rng_(opt.seed) {
  if (!(opt_.Ts > 0) || !std::isfinite(opt_.Ts)) throw std::invalid_argument("Ts = " + fmt(opt_.Ts) + " s must be > 0");
  if (!(opt_.dt > 0) || !(opt_.dt <= opt_.Ts * (1 + 1e-12)))
    throw std::invalid_argument("dt = " + fmt(opt_.dt) + " s must be in (0, Ts = " + fmt(opt_.Ts) + " s]");
  if (road_.z.size() < 2 || !(road_.dt > 0)) throw std::invalid_argument("the road needs at least 2 samples and dt > 0");
  const Params& P = model_.params();
  x_ = model_.trim_state();
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(opt_.initial_offset[i])) throw std::invalid_argument("initial offset is not finite");
    x_[i] += opt_.initial_offset[i];
  }
  x_[X_S_PHI] = x_[X_PHI];
  x_[X_S_VEL] = x_[X_ZC_DOT];
  in_ = inputs_at(road_, 0.0, 0.0);
  mode_ = model_.select_mode(x_, in_);

  // Event instants inside each sample period, as offsets in (0, Ts].
  split_delay(P.actuator.tau, opt_.Ts, act_delay_ticks_, act_offset_);
  cmd_ring_.assign(static_cast<size_t>(act_delay_ticks_ + 2), 0.0);
  std::vector<Event> ev;
  if (act_offset_ > 0) ev.push_back({act_offset_, true, 0});
  for (int j = 0; j < N_SENSORS; ++j) {
    double rest;
    split_delay(P.sensors[j].tau, opt_.Ts, sens_delay_ticks_[j], rest);
    sens_ring_[j].assign(static_cast<size_t>(sens_delay_ticks_[j] + 2), 0.0);
    ev.push_back({opt_.Ts - rest, false, 1 << j});  // sample for tick k+1+n_j is taken at t_{k+1} - rest
  }
  std::sort(ev.begin(), ev.end(), [](const Event& a, const Event& b) { return a.offset < b.offset; });
  for (const Event& e : ev) {
    if (!events_.empty() && std::abs(events_.back().offset - e.offset) < 1e-12 * opt_.Ts) {
      events_.back().actuator |= e.actuator;
      events_.back().sensors |= e.sensors;
    } else {
      events_.push_back(e);
    }
  }
  // Before t = 0 the rig rested at the trim: the first samples of each delay line see it.
  for (int j = 0; j < N_SENSORS; ++j)
    for (long m = 0; m <= sens_delay_ticks_[j]; ++m) sample_sensor(j, 0.0, m);
  for (int j = 0; j < N_SENSORS; ++j) current_[j] = sens_ring_[j][0];

  if (opt_.solver == Solver::Fixed) {
    rk4_ = std::make_unique<RK4Stepper>(model_, road_);
  } else {
    cvode_ = std::make_unique<CvodeStepper>(model_, road_, opt_.rtol, opt_.atol);
    cvode_->reset(0.0, x_, 0.0);
  }
}

PlantLoop::~PlantLoop() = default;

SensorVector PlantLoop::trim_outputs() const { return {0.0, model_.trim().phi0, 0.0}; }

Forces PlantLoop::forces(Mode* mode) const {
  // The mode at this instant (as select_mode sees it), so that recorded forces and flags agree.
  Forces f;
  const Mode m = model_.select_mode(x_, in_, &f);
  if (mode) *mode = m;
  return f;
}

void PlantLoop::hold_road() {
  // The steppers refer to road_: make it constant at the current height from now on.
  road_.t0 = 0.0;
  road_.dt = 1e12;
  road_.z.assign(2, in_.z_R);
  in_.z_R_dot = 0.0;
  if (cvode_) cvode_->reset(t(), x_, in_.u_act);  // the road speed jumps to zero
}

CvodeStats PlantLoop::solver_stats() const { return cvode_ ? cvode_->stats() : CvodeStats{}; }

double PlantLoop::command_for_tick(long tick) const {
  return tick < 0 ? 0.0 : cmd_ring_[ring_index(tick, cmd_ring_.size())];
}

void PlantLoop::sample_sensor(int j, double t, long for_tick) {
  const Sensor& s = model_.params().sensors[j];
  double y;
  if (s.T > 0) {
    y = x_[X_S_ACC + 2 * j];
  } else {
    double yt[N_SENSORS];
    const Inputs in = inputs_at(road_, t, in_.u_act);
    model_.sensor_inputs(x_, model_.forces(x_, in, mode_), yt);
    y = yt[j];
  }
  if (s.noise_std > 0) y += s.noise_std * normal_(rng_);
  if (s.quantum > 0) y = s.quantum * std::round(y / s.quantum);
  sens_ring_[j][ring_index(for_tick, sens_ring_[j].size())] = y;
}

bool PlantLoop::fixed_steps_for(double t0, double t1, long& n, double& h) const {
  if (t1 <= t0) return false;
  n = std::max(1L, static_cast<long>(std::ceil((t1 - t0) / opt_.dt - 1e-9)));
  h = (t1 - t0) / static_cast<double>(n);
  return true;
}

void PlantLoop::integrate(double t0, double t1) {
  if (rk4_) {
    long n;
    double h;
    if (!fixed_steps_for(t0, t1, n, h)) return;
    mode_ = rk4_->steps(x_, t0, n, h, in_.u_act);
    fixed_steps_ += n;
  } else {
    if (t1 <= t0) return;
    cvode_->advance(t1, x_);
    mode_ = cvode_->mode();
  }
  in_ = inputs_at(road_, t1, in_.u_act);
}

bool PlantLoop::check_state(double t) {
  const Geometry& g = model_.params().geometry;
  std::string why;
  if (!x_.allFinite()) {
    why = "the state is no longer finite";
  } else if (x_[X_PHI] < g.phi_min || x_[X_PHI] > g.phi_max) {
    why = "the arm angle phi = " + fmt(x_[X_PHI] * 180.0 / M_PI) + " deg left the rig's range [" +
          fmt(g.phi_min * 180.0 / M_PI) + ", " + fmt(g.phi_max * 180.0 / M_PI) + "] deg (end stop)";
  } else if (std::abs(x_[X_ZC_DOT]) > 100.0) {
    why = "the chassis speed |z_C_dot| = " + fmt(std::abs(x_[X_ZC_DOT])) + " m/s exceeds 100 m/s";
  }
  if (why.empty()) return true;
  ended_ = true;
  reason_ = "diverged at t = " + fmt(t) + " s: " + why;
  return false;
}

void PlantLoop::begin_tick(double F_cmd) {
  if (ended_) throw std::logic_error("the plant has ended (" + reason_ + "); no further ticks");
  if (!std::isfinite(F_cmd)) throw std::invalid_argument("force command is not finite: " + fmt(F_cmd));
  const double t_next = static_cast<double>(k_ + 1) * opt_.Ts;
  if (!road_covers_next_tick())
    throw std::out_of_range("the road ends at t = " + fmt(road_.t_end()) + " s, the plant was asked to run to " +
                            fmt(t_next) + " s");
  const double fmax = model_.params().actuator.force_max;
  cmd_ring_[ring_index(k_, cmd_ring_.size())] = std::clamp(F_cmd, -fmax, fmax);  // the drive saturates
  tk_ = t();
  t_next_ = t_next;
  t_prev_ = tk_;
}

void PlantLoop::apply_command(double t) {
  const double u = command_for_tick(k_ - act_delay_ticks_);
  if (u == in_.u_act) return;
  in_.u_act = u;
  if (cvode_) cvode_->reset(t, x_, u);  // input jump: restart the multistep method
}

void PlantLoop::start_tick() {
  if (act_offset_ == 0.0) apply_command(tk_);
}

double PlantLoop::segment_end(size_t s) const {
  if (s == events_.size()) return t_next_;
  const double off = events_[s].offset;
  return (off >= opt_.Ts * (1 - 1e-12)) ? t_next_ : tk_ + off;
}

bool PlantLoop::end_segment(size_t s) {
  const double t_ev = segment_end(s);
  if (!check_state(t_ev)) return false;
  if (s == events_.size()) {
    ++k_;
    for (int j = 0; j < N_SENSORS; ++j) current_[j] = sens_ring_[j][ring_index(k_, sens_ring_[j].size())];
    return true;
  }
  const Event& e = events_[s];
  for (int j = 0; j < N_SENSORS; ++j)
    if (e.sensors & (1 << j)) sample_sensor(j, t_ev, k_ + 1 + sens_delay_ticks_[j]);
  if (e.actuator) apply_command(t_ev);
  t_prev_ = t_ev;
  return true;
}

void PlantLoop::tick(double F_cmd) {
  begin_tick(F_cmd);
  try {
    start_tick();
    for (size_t s = 0; s <= events_.size(); ++s) {
      integrate(t_prev_, segment_end(s));
      if (!end_segment(s)) return;
    }
  } catch (const std::runtime_error& err) {  // solver failure: the run ends, saying why
    ended_ = true;
    reason_ = std::string("diverged at t = ") + fmt(tk_) + " s: " + err.what();
  }
}

namespace {
const char* kSignals[] = {"t",       "z_C",      "z_C_dot",  "phi",     "phi_dot",  "z_C_ddot", "phi_ddot",
                          "l_S",     "travel",   "F_act",    "F_cmd",   "F_tyre",   "F_tyre_dyn", "F_spring",
                          "F_damper", "F_fric",  "F_strut",  "z_R",     "z_W",      "acc_meas", "phi_meas",
                          "vel_meas", "stick",   "contact",  "fric_state"};
constexpr size_t kNumSignals = sizeof(kSignals) / sizeof(kSignals[0]);
}  // namespace

const std::vector<std::string>& signal_names() {
  static const std::vector<std::string> names(kSignals, kSignals + kNumSignals);
  return names;
}

Run::Run(const Params& p, double m_C, const Road& road, const Controller* controller, double t_end,
         const LoopOptions& opt, int record_every, double settle)
    : loop_(p, m_C, road, opt), l_Tstar_(p.geometry.l_Tstar), settle_(settle) {
  if (!(t_end > 0) || !std::isfinite(t_end)) throw std::invalid_argument("t_end = " + fmt(t_end) + " s must be > 0");
  N_ = std::lround(t_end / opt.Ts);
  if (N_ < 1 || std::abs(static_cast<double>(N_) * opt.Ts - t_end) > 1e-6 * opt.Ts)
    throw std::invalid_argument("t_end = " + fmt(t_end) + " s must be a whole number of sample times Ts = " + fmt(opt.Ts) + " s");
  if (road.t0 > 1e-12 || road.t_end() < t_end - 1e-9 * opt.Ts)
    throw std::invalid_argument("the road covers t = " + fmt(road.t0) + ".." + fmt(road.t_end()) +
                                " s but the simulation runs over 0.." + fmt(t_end) + " s");
  if (record_every < 0) throw std::invalid_argument("record_every must be >= 0 (0: summary metrics only)");
  if (!(settle >= 0) || !std::isfinite(settle)) throw std::invalid_argument("settle = " + fmt(settle) + " s must be >= 0");
  if (settle > 0) (void)QuietJudge(opt.Ts, settle);  // a quiet time too short for the verdict: refused up front
  keep_ = record_every > 0;
  every_ = keep_ ? record_every : 1;
  ctrl_ = controller ? controller->clone() : nullptr;
  if (ctrl_) ctrl_->reset();
  rec_.names = signal_names();
  rec_.signals.assign(kNumSignals, {});
  if (keep_)
    for (auto& sig : rec_.signals) sig.reserve(static_cast<size_t>(N_ / every_ + 2));
  sample(keep_);
}

// Metrics see every tick; only the stored signals are thinned by record_every.
void Run::sample(bool store) {
  const State& x = loop_.state();
  const Trim& tr = loop_.model().trim();
  Mode m;
  const Forces f = loop_.forces(&m);
  s_acc_ += f.z_C_ddot * f.z_C_ddot;
  s_tr_ += (f.l_S - tr.l_S0) * (f.l_S - tr.l_S0);
  s_ty_ += (f.F_R - tr.F_R0) * (f.F_R - tr.F_R0);
  s_z_ += (x[X_ZC] - tr.z_C0) * (x[X_ZC] - tr.z_C0);
  rec_.max_abs_F_act = std::max(rec_.max_abs_F_act, std::abs(f.F_act));
  rec_.max_abs_travel = std::max(rec_.max_abs_travel, std::abs(f.l_S - tr.l_S0));
  if (!store) return;
  const Inputs& in = loop_.inputs();
  const SensorVector& y = loop_.sensors();
  const double zW = x[X_ZC] - l_Tstar_ * std::cos(x[X_PHI]);
  const double v[kNumSignals] = {loop_.t(), x[X_ZC], x[X_ZC_DOT], x[X_PHI], x[X_PHI_DOT], f.z_C_ddot, f.phi_ddot,
                                 f.l_S, f.l_S - tr.l_S0, f.F_act, u_prev_, f.F_R, f.F_R - tr.F_R0, f.F_spring,
                                 f.F_damper, f.F_fric, f.F_S, in.z_R, zW, y[0], y[1], y[2],
                                 m.friction == FrictionMode::Stick ? 1.0 : 0.0, m.contact ? 1.0 : 0.0, x[X_FRIC]};
  for (size_t i = 0; i < kNumSignals; ++i) rec_.signals[i].push_back(v[i]);
}

void Run::after_tick() {
  if (loop_.ended()) {
    if (phase_ == Phase::Main) end_main();
    else end_quiet();
    phase_ = Phase::Done;
    return;
  }
  u_prev_ = ctrl_ ? ctrl_->update(y_) : 0.0;
  if (phase_ == Phase::Main) {
    ++k_;
    sample(keep_ && (k_ % every_ == 0 || k_ == N_));
    if (k_ < N_) return;
    end_main();
    if (settle_ > 0) {
      start_quiet();
    } else {
      phase_ = Phase::Done;
    }
    return;
  }
  // The quiet road: the chassis speed's envelope says whether the rig comes to rest, decays, holds
  // a limit cycle or grows (verdict.hpp).
  if (!judge_->add(loop_.state()[X_ZC_DOT], loop_.forces().F_act) || ++kq_ >= n_quiet_) {
    end_quiet();
    phase_ = Phase::Done;
  }
}

void Run::end_main() {
  const double n_samples = static_cast<double>(loop_.k() + 1);
  rec_.t_end = loop_.t();
  rec_.rms_acc = std::sqrt(s_acc_ / n_samples);
  rec_.rms_travel = std::sqrt(s_tr_ / n_samples);
  rec_.rms_tyre = std::sqrt(s_ty_ / n_samples);
  rec_.rms_z_C = std::sqrt(s_z_ / n_samples);
}

void Run::start_quiet() {
  // Hold the road still and let the closed loop run on.
  loop_.hold_road();
  t_quiet0_ = loop_.t();
  judge_.emplace(loop_.options().Ts, settle_);
  n_quiet_ = std::lround(settle_ / loop_.options().Ts);
  kq_ = 0;
  phase_ = Phase::Quiet;
  if (n_quiet_ <= 0) {
    end_quiet();
    phase_ = Phase::Done;
  }
}

void Run::end_quiet() {
  rec_.t_quiet = loop_.t() - t_quiet0_;
  const Verdict v = judge_->verdict();
  rec_.verdict = v.kind;
  rec_.decay_rate = v.decay_rate;
  rec_.cycle_amplitude = v.cycle_amplitude;
  rec_.cycle_force = v.cycle_force;
  rec_.cycle_frequency = v.cycle_frequency;
}

SimRecord Run::finish() {
  if (loop_.ended()) {
    rec_.ended = "diverged";
    rec_.reason = loop_.reason();
    rec_.verdict = "diverged";
  }
  // stable: neither a sustained (or growing) oscillation nor a divergence
  rec_.stable = !loop_.ended() && (settle_ <= 0 || rec_.verdict == "settled" || rec_.verdict == "decaying");
  rec_.fixed_steps = loop_.fixed_steps();
  const CvodeStats cv = loop_.solver_stats();
  rec_.cvode_steps = cv.steps;
  rec_.cvode_rhs_evals = cv.rhs_evals;
  rec_.cvode_roots = cv.roots;
  return std::move(rec_);
}

SimRecord simulate(const Params& p, double m_C, const Road& road, const Controller* controller, double t_end,
                   const LoopOptions& opt, int record_every, double settle) {
  Run run(p, m_C, road, controller, t_end, opt, record_every, settle);
  while (!run.done()) {
    run.before_tick();
    run.loop().tick(run.command());
    run.after_tick();
  }
  return run.finish();
}

}  // namespace qcar

#include "qcar/plant.hpp"

#include "plant_kernel.hpp"
#include "qcar/friction.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace qcar {

namespace {
constexpr double kPi = 3.14159265358979323846;

double deg(double rad) { return rad * 180.0 / kPi; }

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

std::string num(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

bool uses_karnopp(FrictionModel f) { return f == FrictionModel::CoulombViscous || f == FrictionModel::Stribeck; }

// Breakaway/sliding level of the Karnopp-type models: constant for Coulomb, the lagged
// Stribeck level for eq. (8) (without lag when T_strib = 0).
double karnopp_level(const Friction& fr, const State& x, double v) {
  if (fr.model == FrictionModel::CoulombViscous) return fr.F_coul;
  return fr.T_strib > 0 ? x[X_FRIC] : fr.F_coul + (fr.F_stat - fr.F_coul) * qexp(-std::abs(v) * (1.0 / fr.v_strib));
}

// The equilibrium condition (phi-row of Lagrange's equations at rest):
// l_A l_T F_S(phi) / l_S(phi) = l* m_C g, written as a residual increasing in phi.
double trim_residual(const Params& p, double m_C, double phi) {
  const Geometry& g = p.geometry;
  const double l = strut_length(g, phi);
  const double F = p.strut.spring.eval(p.strut.free_length - l);
  return g.l_A * g.l_T * F / l - g.l_Tstar * m_C * p.gravity;
}
}  // namespace

void Params::validate() const {
  // A safety net for C++ users; qcar.params gives the user-facing messages with file context.
  auto pos = [](double v, const char* name) { require(std::isfinite(v) && v > 0, std::string(name) + " = " + num(v) + " must be positive and finite"); };
  auto nonneg = [](double v, const char* name) { require(std::isfinite(v) && v >= 0, std::string(name) + " = " + num(v) + " must be >= 0 and finite"); };
  pos(m_W, "m_W");
  pos(gravity, "gravity");
  pos(geometry.l_A, "geometry.l_A");
  pos(geometry.l_T, "geometry.l_T");
  pos(geometry.l_Tstar, "geometry.l_Tstar");
  require(geometry.phi_min > 0 && geometry.phi_max < kPi && geometry.phi_min < geometry.phi_max,
          "geometry.phi_min/phi_max = " + num(deg(geometry.phi_min)) + "/" + num(deg(geometry.phi_max)) +
              " deg must satisfy 0 < phi_min < phi_max < 180");
  pos(tyre.c_W, "tyre.c_W");
  nonneg(tyre.d_W, "tyre.d_W");
  pos(strut.free_length, "strut.free_length");
  nonneg(actuator.T, "actuator.T");
  pos(actuator.d, "actuator.d");
  nonneg(actuator.tau, "actuator.tau");
  pos(actuator.force_max, "actuator.force_max");
  pos(actuator.rate_max, "actuator.rate_max");
  for (int j = 0; j < N_SENSORS; ++j) {
    const Sensor& s = sensors[j];
    const std::string name = std::string("sensors.") + Sensors::name(j) + ".";
    nonneg(s.T, (name + "T").c_str());
    pos(s.d, (name + "d").c_str());
    nonneg(s.tau, (name + "tau").c_str());
    nonneg(s.noise_std, (name + "noise_std").c_str());
    nonneg(s.quantum, (name + "quantum").c_str());
  }
  const Friction& f = friction;
  if (f.model != FrictionModel::None) {
    nonneg(f.F_coul, "friction.F_coul");
    nonneg(f.d_visc, "friction.d_visc");
    require(f.F_stat >= f.F_coul, "friction.F_stat = " + num(f.F_stat) + " must be >= friction.F_coul = " + num(f.F_coul));
    pos(f.v_strib, "friction.v_strib");
    nonneg(f.T_strib, "friction.T_strib");
    pos(f.eps, "friction.eps");
    pos(f.tau_stick, "friction.tau_stick");
    if (f.model == FrictionModel::LuGre) {
      pos(f.sigma0, "friction.sigma0");
      nonneg(f.sigma1, "friction.sigma1");
    }
  }
}

Trim equilibrium(const Params& p, double m_C) {
  require(std::isfinite(m_C) && m_C > 0, "m_C = " + num(m_C) + " kg must be a positive, finite mass");
  const Geometry& g = p.geometry;
  double lo = g.phi_min, hi = g.phi_max;
  const double r_lo = trim_residual(p, m_C, lo), r_hi = trim_residual(p, m_C, hi);
  if (r_hi < 0) {
    const double l = strut_length(g, hi);
    throw std::invalid_argument(
        "the strut cannot hold m_C = " + num(m_C) + " kg: at the arm's end stop phi_max = " + num(deg(hi)) +
        " deg the spring force is " + num(p.strut.spring.eval(p.strut.free_length - l)) + " N, the payload needs " +
        num(g.l_Tstar * m_C * p.gravity * l / (g.l_A * g.l_T)) + " N");
  }
  if (r_lo > 0)
    throw std::invalid_argument("m_C = " + num(m_C) + " kg is too light for the spring: the arm would rest above phi_min = " +
                                num(deg(lo)) + " deg");
  for (int i = 0; i < 200 && hi - lo > 1e-16; ++i) {  // residual is monotone in phi: bisection is exact enough
    const double mid = 0.5 * (lo + hi);
    (trim_residual(p, m_C, mid) < 0 ? lo : hi) = mid;
  }
  Trim t;
  t.m_C = m_C;
  t.phi0 = 0.5 * (lo + hi);
  t.l_S0 = strut_length(g, t.phi0);
  t.F_S0 = p.strut.spring.eval(p.strut.free_length - t.l_S0);
  t.F_R0 = (m_C + p.m_W) * p.gravity;
  t.z_W0 = -t.F_R0 / p.tyre.c_W;  // road at 0, tyre compressed by its static load
  t.z_C0 = t.z_W0 + g.l_Tstar * std::cos(t.phi0);
  return t;
}

double calibrate_free_length(const Params& p, double m_ref, double phi_ref) {
  const Geometry& g = p.geometry;
  const double l = strut_length(g, phi_ref);
  const double F_S0 = g.l_Tstar * m_ref * p.gravity * l / (g.l_A * g.l_T);
  Characteristic spring = p.strut.spring;
  spring.prepare();
  return l + spring.inverse(F_S0);
}

Model::Model(const Params& p, double m_C) : p_(p), m_C_(m_C) {
  p_.strut.spring.prepare();
  p_.strut.damper.prepare();
  p_.validate();
  trim_ = equilibrium(p_, m_C);
  build_constants();
}

Model::Model(const Model& o) : p_(o.p_), m_C_(o.m_C_), trim_(o.trim_) { build_constants(); }

void Model::build_constants() {
  const Geometry& g = p_.geometry;
  const Friction& fr = p_.friction;
  const Actuator& a = p_.actuator;
  ModelConstants& c = c_;
  c.mW = p_.m_W;
  c.grav = p_.gravity;
  c.lt = g.l_Tstar;
  const double k = g.l_A * g.l_T;
  c.l2 = g.l_A * g.l_A + g.l_T * g.l_T;
  c.k2 = 2.0 * k;
  c.negk = -k;
  c.mWlt = c.mW * c.lt;
  c.mWltlt = c.mWlt * c.lt;
  c.mWg = c.mW * c.grav;
  c.mW2lt = c.mW * c.mWlt;
  c.negmWlt = -c.mW * c.lt;
  c.cW = p_.tyre.c_W;
  c.dW = p_.tyre.d_W;
  c.lift_off = p_.tyre.lift_off;
  c.spring = &p_.strut.spring;
  c.damper = &p_.strut.damper;
  c.free_length = p_.strut.free_length;
  c.fmodel = fr.model;
  c.F_coul = fr.F_coul;
  c.dF = fr.F_stat - fr.F_coul;
  c.inv_v_strib = 1.0 / fr.v_strib;
  c.T_strib = fr.T_strib;
  c.inv_T_strib = fr.T_strib > 0 ? 1.0 / fr.T_strib : 0.0;
  c.d_visc = fr.d_visc;
  c.eps_window = fr.eps * (1.0 + 1e-6);
  c.inv_tau_stick = 1.0 / fr.tau_stick;
  c.sigma0 = fr.sigma0;
  c.sigma1 = fr.sigma1;
  c.act_T = a.T;
  c.act_2dT = 2.0 * a.d * a.T;
  c.inv_act_TT = a.T > 0 ? 1.0 / (a.T * a.T) : 0.0;
  c.rate_max = a.rate_max;
  for (int i = 0; i < N_SENSORS; ++i) {
    const Sensor& sn = p_.sensors[i];
    c.sens_T[i] = sn.T;
    c.sens_2dT[i] = 2.0 * sn.d * sn.T;
    c.inv_sens_TT[i] = sn.T > 0 ? 1.0 / (sn.T * sn.T) : 0.0;
  }
  c.mC = m_C_;
  c.mCW = m_C_ + c.mW;
  c.mCg = c.mC * c.grav;
  c.inv_mCW = 1.0 / c.mCW;
}

namespace {
InputsT<double> inputs_t(const Inputs& u) { return {u.z_R, u.z_R_dot, u.u_act}; }
ForcesT<double> forces_t_of(const Forces& f) {
  return {f.l_S, f.l_S_dot, f.F_R, f.tyre_compression, f.F_spring, f.F_damper, f.F_fric, f.F_act, f.F_S,
          f.F_ext, f.z_C_ddot, f.phi_ddot, f.F_other, f.a_phi, f.b_phi, f.a_z, f.b_z};
}
}  // namespace

Forces Model::forces(const State& x, const Inputs& u, const Mode& m) const {
  return to_forces(forces_t(c_, mass_of(c_), x.data(), inputs_t(u), from_mode(m)));
}

void Model::sensor_inputs(const State& x, const Forces& f, double* y) const {
  y[SENSOR_ACC] = f.z_C_ddot;
  y[SENSOR_PHI] = x[X_PHI];
  y[SENSOR_VEL] = x[X_ZC_DOT];
}

void Model::rhs(const State& x, const Inputs& u, const Mode& m, State& dx) const {
  const InputsT<double> in = inputs_t(u);
  rhs_from_t(c_, x.data(), in, forces_t(c_, mass_of(c_), x.data(), in, from_mode(m), false), dx.data());
}

void Model::rhs_from(const State& x, const Inputs& u, const Forces& f, State& dx) const {
  rhs_from_t(c_, x.data(), inputs_t(u), forces_t_of(f), dx.data());
}

Mode Model::select_mode(const State& x, const Inputs& u, Forces* out) const {
  ForcesT<double> f;
  const ModeT<double> m = select_mode_t(c_, mass_of(c_), x.data(), inputs_t(u), f);
  if (out) *out = to_forces(f);
  return to_mode(m);
}

void Model::switch_functions(const State& x, const Inputs& u, const Mode& m, double* g) const {
  const Friction& fr = p_.friction;
  g[0] = g[1] = g[2] = 1.0;
  if (uses_karnopp(fr.model)) {
    const Forces f = forces(x, u, m);
    if (m.friction == FrictionMode::Stick) {
      g[0] = karnopp_level(fr, x, f.l_S_dot) - std::abs(f.F_ext);  // breakaway
    } else {
      g[0] = m.slip_dir * f.l_S_dot - fr.eps;       // slowed into the stick window
      g[1] = m.slip_dir * f.l_S_dot;                // velocity reversal
    }
  }
  if (p_.tyre.lift_off) {
    bool contact = true;
    const ForcesT<double> f = forces_base(c_, mass_of(c_), x.data(), inputs_t(u), contact, false);
    // Lift-off when the contact force falls to zero; touch-down when compression and force are both positive.
    g[2] = m.contact ? f.F_R : std::min(f.tyre_compression, f.F_R);
  }
}

Mode Model::after_roots(const State& x, const Inputs& u, const Mode& m, const int* fired) const {
  Mode next = m;
  if (fired[2]) next.contact = !m.contact;  // lift-off <-> touch-down
  if (fired[0] || fired[1]) {
    const Friction& fr = p_.friction;
    const Forces f = forces(x, u, m);
    const int push = f.F_ext > 0 ? 1 : -1;
    if (m.friction == FrictionMode::Stick) {
      next.friction = FrictionMode::Slip;  // breakaway: |F_ext| reached the static level
      next.slip_dir = push;
    } else if (std::abs(f.F_ext) <= karnopp_level(fr, x, f.l_S_dot)) {
      next.friction = FrictionMode::Stick;  // slowed into the window (or reversing) and held
    } else if (fired[1]) {
      next.slip_dir = push;  // reversal while pushed on: slide the way the force pushes
    }
  }
  return next;
}

void Model::root_directions(const Mode& m, int* dir) const {
  dir[0] = -1;
  dir[1] = -1;
  dir[2] = m.contact ? -1 : 1;
}

State Model::trim_state() const {
  State x = State::Zero();
  x[X_ZC] = trim_.z_C0;
  x[X_PHI] = trim_.phi0;
  x[X_FRIC] = friction_rest_state(p_.friction);
  x[X_S_PHI] = trim_.phi0;
  return x;
}

double Model::energy(const State& x, double z_R) const {
  const double lt = p_.geometry.l_Tstar, phi = x[X_PHI], zd = x[X_ZC_DOT], pd = x[X_PHI_DOT];
  const double kin = 0.5 * m_C_ * zd * zd +
                     0.5 * p_.m_W * (pd * pd * lt * lt + 2.0 * std::sin(phi) * pd * lt * zd + zd * zd);
  const double grav = p_.gravity * (m_C_ * x[X_ZC] + p_.m_W * (x[X_ZC] - lt * std::cos(phi)));
  const double spring = p_.strut.spring.integral(p_.strut.free_length - strut_length(p_.geometry, phi));
  const double xi = z_R - (x[X_ZC] - lt * std::cos(phi));
  const double tyre = (xi > 0 || !p_.tyre.lift_off) ? 0.5 * p_.tyre.c_W * xi * xi : 0.0;
  return kin + grav + spring + tyre;
}

}  // namespace qcar

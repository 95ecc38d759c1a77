// The plant's right-hand side, mode selection and RK4 step, written once for any lane type V
// (lane_math.hpp): V = double is Model's and the fixed stepper's, a 4-wide V steps four cases of a
// batch at once. The discrete mode is per lane (masks: stick/slip, its direction, contact), the
// model's options are the same for every lane (plain branches). Every lane gives what V = double
// gives: the same operations in the same order.
//
// Private header, anonymous namespace: see lane_math.hpp.
#pragma once
#include "lane_math.hpp"
#include "qcar/plant.hpp"
#include "qcar/road.hpp"

#include <vector>

namespace qcar {
namespace {

template <class V>
struct ForcesT {
  V l_S, l_S_dot, F_R, tyre_compression, F_spring, F_damper, F_fric, F_act, F_S, F_ext, z_C_ddot, phi_ddot, F_other,
      a_phi, b_phi, a_z, b_z;
};

template <class V>
struct ModeT {
  MaskOf<V> stick;  // friction stuck
  V dir;            // sliding direction, +-1
  MaskOf<V> contact;
};

template <class V>
struct InputsT {
  V z_R, z_R_dot, u_act;
};

// The mass-dependent constants of each lane.
template <class V>
struct MassT {
  V mC, mCW, mCg, inv_mCW;  // m_C, m_C + m_W, m_C g, 1 / (m_C + m_W)
};

template <class V>
V characteristic(const Characteristic& ch, const V& xq) {
  if (!ch.tabulated()) return ch.slope * xq;
  V out = xq;
  for (int i = 0; i < LaneTraits<V>::N; ++i) set_lane(out, i, ch.eval(lane(xq, i)));
  return out;
}

// Eq. (8)'s steady static/Stribeck level.
template <class V>
V stribeck_level_t(const ModelConstants& c, const V& v) {
  return c.F_coul + c.dF * qexp((-vabs(v)) * c.inv_v_strib);
}

template <class V>
V karnopp_level_t(const ModelConstants& c, const V* x, const V& v) {
  if (c.fmodel == FrictionModel::CoulombViscous) return V(c.F_coul);
  return c.T_strib > 0 ? x[X_FRIC] : stribeck_level_t(c, v);
}

template <class V>
V lugre_zdot_t(const ModelConstants& c, const V& z, const V& v) {
  const V r = v * c.inv_v_strib;
  const V g = c.F_coul + c.dF * qexp((-r) * r);
  return v - ((c.sigma0 * vabs(v)) * z) / g;
}

// Everything but the friction force, with s, co = sin, cos of x's arm angle. decide_contact: the
// contact comes from the tyre (and is returned in contact), else it is the given one. with_ext:
// also F_ext (else 0), which only the mode decision and a stuck strut use.
template <class V>
ForcesT<V> forces_at(const ModelConstants& c, const MassT<V>& m, const V* x, const V& s, const V& co,
                     const InputsT<V>& u, MaskOf<V>& contact, bool decide_contact, bool with_ext = true) {
  const V phid = x[X_PHI_DOT];
  const V l = vsqrt(c.l2 + c.k2 * co);
  const V inv_l = 1.0 / l;
  const V dl = (c.negk * s) * inv_l;               // d l_S / d phi
  const V ddl = ((c.negk * co) - dl * dl) * inv_l;  // from l^2 = ... : l l'' + l'^2 = -k cos phi

  ForcesT<V> f;
  f.l_S = l;
  f.l_S_dot = dl * phid;
  const V xi = u.z_R - (x[X_ZC] - c.lt * co);  // tyre compression
  const V xi_dot = u.z_R_dot - (x[X_ZC_DOT] + (c.lt * s) * phid);
  f.tyre_compression = xi;
  const V F = c.cW * xi + c.dW * xi_dot;
  if (c.lift_off) {
    if (decide_contact) contact = land(xi > 0.0, F > 0.0);  // the tyre cannot pull
    f.F_R = select(contact, F, V(0.0));
  } else {
    if (decide_contact) contact = MaskOf<V>(true);
    f.F_R = F;
  }
  f.F_spring = characteristic(*c.spring, c.free_length - l);
  f.F_damper = -characteristic(*c.damper, f.l_S_dot);
  f.F_act = c.act_T > 0 ? x[X_FACT] : u.u_act;
  f.F_other = (f.F_spring + f.F_damper) + f.F_act;

  // Lagrange: M [z'', phi''] = h with h_z = F_R - (m_C + m_W) g - m_W l* cos(phi) phi'^2 and
  // h_phi = sin(phi) (l* F_R - m_W g l*) + dl F_S (Q_phi of the strut is F_S dl_S/dphi), solved by
  // Cramer's rule, det M = m_W l*^2 (m_C + m_W cos^2). Multiplied out, the gravity terms of phi''
  // cancel exactly (in floating point they would cancel only to rounding), and sin^2 = 1 - cos^2:
  //   a_phi = sin (m_C F_R + m_W^2 l* cos phi'^2) l* / det
  //   a_z = (cos^2 (F_R - m_W g) - m_C g - m_W l* cos phi'^2) / (m_C + m_W cos^2)
  // three operations from F_R to each (F_R comes last in a stage: it needs the stage's speeds).
  const V co2 = co * co;
  const V det = c.mWltlt * (m.mC + c.mW * co2);
  const V inv_det = 1.0 / det;
  const V pd2 = phid * phid;
  f.a_phi = (s * (c.lt * inv_det)) * (m.mC * f.F_R + (c.mW2lt * co) * pd2);
  f.b_phi = (m.mCW * dl) * inv_det;
  f.a_z = (co2 * f.F_R - ((c.mWg * co2 + m.mCg) + (c.mWlt * co) * pd2)) * (c.mWltlt * inv_det);
  f.b_z = ((c.negmWlt * s) * dl) * inv_det;

  // Force the friction element must supply so that l_S'' = -l_S'/tau_stick (the strut stays stuck):
  // l_S'' = dl phi'' + ddl phi'^2; F_ext is minus the friction force needed on top of F_other.
  if (!with_ext) {
    f.F_ext = V(0.0);
    return f;
  }
  const V inv_dl = l / (c.negk * s);  // from l and s, not from dl: beside 1 / l, not after it
  const V phi_dd_req = ((-f.l_S_dot) * c.inv_tau_stick - (ddl * phid) * phid) * inv_dl;
  const V inv_b_phi = (det * inv_dl) * m.inv_mCW;
  f.F_ext = -((phi_dd_req - f.a_phi) * inv_b_phi - f.F_other);
  return f;
}

template <class V>
ForcesT<V> forces_base(const ModelConstants& c, const MassT<V>& m, const V* x, const InputsT<V>& u,
                       MaskOf<V>& contact, bool decide_contact, bool with_ext = true) {
  V s, co;
  qsincos(x[X_PHI], s, co);
  return forces_at(c, m, x, s, co, u, contact, decide_contact, with_ext);
}

template <class V>
void apply_friction_t(const ModelConstants& c, ForcesT<V>& f, const V* x, const ModeT<V>& m) {
  switch (c.fmodel) {
    case FrictionModel::None:
      f.F_fric = V(0.0);
      break;
    case FrictionModel::CoulombViscous:
    case FrictionModel::Stribeck: {
      // sliding branch of eq. (8): -level * dir - d_visc * v
      const bool all_stuck = all(m.stick);
      const V slip = all_stuck ? V(0.0) : (-karnopp_level_t(c, x, f.l_S_dot)) * m.dir - c.d_visc * f.l_S_dot;
      f.F_fric = select(m.stick, -f.F_ext, slip);
      break;
    }
    case FrictionModel::LuGre:
      f.F_fric = -((c.sigma0 * x[X_FRIC] + c.sigma1 * lugre_zdot_t(c, x[X_FRIC], f.l_S_dot)) + c.d_visc * f.l_S_dot);
      break;
  }
  f.F_S = f.F_other + f.F_fric;
  f.phi_ddot = f.a_phi + f.b_phi * f.F_S;
  f.z_C_ddot = f.a_z + f.b_z * f.F_S;
}

// The forces in mode m, with s, co = sin, cos of x's arm angle. with_ext = false: F_ext only where
// needed (a stuck lane), else 0.
template <class V>
ForcesT<V> forces_in(const ModelConstants& c, const MassT<V>& mass, const V* x, const V& s, const V& co,
                     const InputsT<V>& u, const ModeT<V>& m, bool with_ext = true) {
  MaskOf<V> contact = m.contact;
  ForcesT<V> f = forces_at(c, mass, x, s, co, u, contact, false, with_ext || any(m.stick));
  apply_friction_t(c, f, x, m);
  return f;
}

template <class V>
ForcesT<V> forces_t(const ModelConstants& c, const MassT<V>& mass, const V* x, const InputsT<V>& u,
                    const ModeT<V>& m, bool with_ext = true) {
  V s, co;
  qsincos(x[X_PHI], s, co);
  return forces_in(c, mass, x, s, co, u, m, with_ext);
}

// The mode at x (eq. 8 stick test with window eps; tyre contact from compression and force) and the
// forces in it; s, co = sin, cos of x's arm angle.
template <class V>
ModeT<V> select_mode_at(const ModelConstants& c, const MassT<V>& mass, const V* x, const V& s, const V& co,
                        const InputsT<V>& u, ForcesT<V>& f) {
  ModeT<V> m;
  m.stick = MaskOf<V>(false);
  m.dir = V(1.0);
  f = forces_at(c, mass, x, s, co, u, m.contact, true);
  if (c.fmodel == FrictionModel::CoulombViscous || c.fmodel == FrictionModel::Stribeck) {
    const V v = f.l_S_dot;
    const V level = karnopp_level_t(c, x, v);
    // The window allows a hair above eps so that CVODE's root at |v| = eps lands inside it.
    const MaskOf<V> window = vabs(v) <= c.eps_window;
    const MaskOf<V> held = vabs(f.F_ext) <= level;
    m.stick = land(window, held);
    // breakaway in the direction of the applied force; outside the window, the sliding direction
    const V push = select(f.F_ext > 0.0, V(1.0), V(-1.0));
    const V slide = select(v > 0.0, V(1.0), V(-1.0));
    m.dir = select(window, select(held, V(1.0), push), slide);
  }
  apply_friction_t(c, f, x, m);
  return m;
}

template <class V>
ModeT<V> select_mode_t(const ModelConstants& c, const MassT<V>& mass, const V* x, const InputsT<V>& u,
                       ForcesT<V>& f) {
  V s, co;
  qsincos(x[X_PHI], s, co);
  return select_mode_at(c, mass, x, s, co, u, f);
}

// with_sensors = false: the sensor lags' derivatives are left out (the RK4 step has them in closed form).
template <class V>
void rhs_from_t(const ModelConstants& c, const V* x, const InputsT<V>& u, const ForcesT<V>& f, V* dx,
                bool with_sensors = true) {
  dx[X_ZC] = x[X_ZC_DOT];
  dx[X_ZC_DOT] = f.z_C_ddot;
  dx[X_PHI] = x[X_PHI_DOT];
  dx[X_PHI_DOT] = f.phi_ddot;
  if (c.act_T > 0) {
    V Fdd = ((u.u_act - x[X_FACT]) - c.act_2dT * x[X_FACT_DOT]) * c.inv_act_TT;
    // Rate limit: the force slope cannot grow past rate_max.
    const V r = x[X_FACT_DOT];
    Fdd = select(lor(land(r >= c.rate_max, Fdd > 0.0), land(r <= -c.rate_max, Fdd < 0.0)), V(0.0), Fdd);
    dx[X_FACT] = r;
    dx[X_FACT_DOT] = Fdd;
  } else {
    dx[X_FACT] = dx[X_FACT_DOT] = V(0.0);
  }
  switch (c.fmodel) {
    case FrictionModel::Stribeck:
      dx[X_FRIC] = c.T_strib > 0 ? (stribeck_level_t(c, f.l_S_dot) - x[X_FRIC]) * c.inv_T_strib : V(0.0);
      break;
    case FrictionModel::LuGre:
      dx[X_FRIC] = lugre_zdot_t(c, x[X_FRIC], f.l_S_dot);
      break;
    default:
      dx[X_FRIC] = V(0.0);
  }
  if (!with_sensors) return;
  const V y[N_SENSORS] = {f.z_C_ddot, x[X_PHI], x[X_ZC_DOT]};  // Model::sensor_inputs
  for (int i = 0; i < N_SENSORS; ++i) {
    const int k = X_S_ACC + 2 * i;
    if (c.sens_T[i] > 0) {
      dx[k] = x[k + 1];
      dx[k + 1] = ((y[i] - x[k]) - c.sens_2dT[i] * x[k + 1]) * c.inv_sens_TT[i];
    } else {
      dx[k] = dx[k + 1] = V(0.0);
    }
  }
}

// The roads of the lanes, for evaluating them side by side.
template <class V>
struct RoadsT {
  const Road* const* road;  // one per lane
  V t0, dt, inv_dt;
};

template <class V>
RoadsT<V> roads_of(const Road* const* roads) {
  constexpr int N = LaneTraits<V>::N;
  double t0[N], dt[N], inv_dt[N];
  for (int i = 0; i < N; ++i) {
    t0[i] = roads[i]->t0;
    dt[i] = roads[i]->dt;
    inv_dt[i] = 1.0 / dt[i];
  }
  RoadsT<V> r{roads, 0.0, 0.0, 0.0};
  load(r.t0, t0);
  load(r.dt, dt);
  load(r.inv_dt, inv_dt);
  return r;
}

// Road::eval for each lane; inside the road's interior (the cubic's central tangents) the same
// operations side by side, elsewhere Road::eval itself lane by lane.
template <class V>
InputsT<V> road_inputs(const RoadsT<V>& roads, const V& t, const V& u_act) {
  constexpr int N = LaneTraits<V>::N;
  InputsT<V> in{t, t, u_act};
  {
    const V s = (t - roads.t0) / roads.dt;
    const V tr = vtrunc(s);
    double p0[N], p1[N], m0[N], m1[N], kd[N], sd[N];
    store(tr, kd);
    store(s, sd);
    bool inside = all(t >= roads.t0);
    for (int i = 0; i < N && inside; ++i) {
      const double* z = roads.road[i]->z.data();
      const double n = static_cast<double>(roads.road[i]->z.size());
      inside = kd[i] >= 1.0 && kd[i] + 3.0 <= n && sd[i] <= n - 1.0;
      if (!inside) break;
      const size_t k = static_cast<size_t>(kd[i]);
      p0[i] = z[k];
      p1[i] = z[k + 1];
      m0[i] = 0.5 * (z[k + 1] - z[k - 1]);
      m1[i] = 0.5 * (z[k + 2] - z[k]);
    }
    if (inside) {
      V P0, P1, M0, M1, K;
      load(P0, p0);
      load(P1, p1);
      load(M0, m0);
      load(M1, m1);
      load(K, kd);
      const V u = s - K;
      const V u2 = u * u, u3 = u2 * u;
      in.z_R = (2.0 * u3 - 3.0 * u2 + 1.0) * P0 + (u3 - 2.0 * u2 + u) * M0 + (-2.0 * u3 + 3.0 * u2) * P1 +
               (u3 - u2) * M1;
      in.z_R_dot = ((6.0 * u2 - 6.0 * u) * P0 + (3.0 * u2 - 4.0 * u + 1.0) * M0 + (-6.0 * u2 + 6.0 * u) * P1 +
                    (3.0 * u2 - 2.0 * u) * M1) /
                   roads.dt;
      return in;
    }
  }
  for (int i = 0; i < N; ++i) {
    double z, zd;
    roads.road[i]->eval(lane(t, i), z, zd);
    set_lane(in.z_R, i, z);
    set_lane(in.z_R_dot, i, zd);
  }
  return in;
}

template <class V>
void road_step(const RoadsT<V>& roads, const V& t, const V& h, const V& u_act, InputsT<V>& in0, InputsT<V>& inh,
               InputsT<V>& in1);

// road_step for V = double on each lane: what each case gets on its own (lanes on different pieces).
template <class V>
void road_step_by_lane(const RoadsT<V>& roads, const V& t, const V& h, const V& u_act, InputsT<V>& in0,
                       InputsT<V>& inh, InputsT<V>& in1) {
  in0 = inh = in1 = InputsT<V>{t, t, u_act};
  InputsT<V>* out[3] = {&in0, &inh, &in1};
  for (int i = 0; i < LaneTraits<V>::N; ++i) {
    const Road* road = roads.road[i];
    const RoadsT<double> one{&road, lane(roads.t0, i), lane(roads.dt, i), lane(roads.inv_dt, i)};
    InputsT<double> r[3];
    road_step(one, lane(t, i), lane(h, i), lane(u_act, i), r[0], r[1], r[2]);
    for (int j = 0; j < 3; ++j) {
      set_lane(out[j]->z_R, i, r[j].z_R);
      set_lane(out[j]->z_R_dot, i, r[j].z_R_dot);
    }
  }
}

// The road at a step's three instants t, t + h/2, t + h. Where all three lie on one interior piece of
// every lane's road (the cubic between samples k and k + 1, central tangents at both, k >= 1 and
// k + 2 <= n - 1: a 1 ms road holds ten 0.1 ms steps per piece), the piece is written once in powers
// of u = s - k and evaluated by Horner's rule; elsewhere road_inputs at each instant. The two forms
// are the same cubic, different in rounding only.
template <class V>
void road_step(const RoadsT<V>& roads, const V& t, const V& h, const V& u_act, InputsT<V>& in0, InputsT<V>& inh,
               InputsT<V>& in1) {
  constexpr int N = LaneTraits<V>::N;
  const V th = t + 0.5 * h, t1 = t + h;
  const V s0 = (t - roads.t0) * roads.inv_dt, s1 = (t1 - roads.t0) * roads.inv_dt;
  double sd0[N], sd1[N], kd[N], a0[N], a1[N], a2[N], a3[N];
  store(s0, sd0);
  store(s1, sd1);
  bool inside = true;
  for (int i = 0; i < N && inside; ++i) {
    const std::vector<double>& z = roads.road[i]->z;
    const double n = static_cast<double>(z.size());
    inside = sd0[i] >= 1.0 && sd0[i] + 2.0 < n;  // false for NaN
    if (!inside) break;
    const size_t k = static_cast<size_t>(sd0[i]);
    kd[i] = static_cast<double>(k);
    inside = sd1[i] <= kd[i] + 1.0;
    const double p0 = z[k], p1 = z[k + 1], m0 = 0.5 * (z[k + 1] - z[k - 1]), m1 = 0.5 * (z[k + 2] - z[k]);
    a0[i] = p0;
    a1[i] = m0;
    a2[i] = (3.0 * (p1 - p0) - 2.0 * m0) - m1;
    a3[i] = (2.0 * (p0 - p1) + m0) + m1;
  }
  if (!inside) {
    if constexpr (N == 1) {
      in0 = road_inputs(roads, t, u_act);
      inh = road_inputs(roads, th, u_act);
      in1 = road_inputs(roads, t1, u_act);
    } else {
      road_step_by_lane(roads, t, h, u_act, in0, inh, in1);
    }
    return;
  }
  V K, A0, A1, A2, A3;
  load(K, kd);
  load(A0, a0);
  load(A1, a1);
  load(A2, a2);
  load(A3, a3);
  const V B2 = 2.0 * A2, B3 = 3.0 * A3;
  const V u[3] = {s0 - K, (th - roads.t0) * roads.inv_dt - K, s1 - K};
  InputsT<V>* out[3] = {&in0, &inh, &in1};
  for (int j = 0; j < 3; ++j) {
    out[j]->z_R = A0 + u[j] * (A1 + u[j] * (A2 + u[j] * A3));
    out[j]->z_R_dot = (A1 + u[j] * (B2 + u[j] * B3)) * roads.inv_dt;
    out[j]->u_act = u_act;
  }
}

// One RK4 step of size h of the sensor lags, in closed form. A lag is linear, s' = A s + b y with
// s = (value, rate), A = [[0, 1], [-w, -2 d T w]], b = (0, w), w = 1 / T^2, and nothing of the plant
// depends on it: RK4's four stages then give exactly (in exact arithmetic)
//   s_next = P s + G1 y1 + G2 y2 + G3 y3 + G4 y4,  H = h A,
//   P = I + H + H^2/2 + H^3/6 + H^4/24,  G1 = h/6 (I + H + H^2/2 + H^3/4) b,
//   G2 = h/6 (2 I + H + H^2/2) b,  G3 = h/6 (2 I + H) b,  G4 = h/6 b,
// with y1..y4 the stages' inputs (Model::sensor_inputs): the step's stages skip the lags.
template <class V>
struct SensorStepT {
  V P[N_SENSORS][4];      // row-major 2 x 2
  V G[N_SENSORS][4][2];   // G1..G4
};

template <class V>
void lag_times(const ModelConstants& c, int i, const V& h, const V* v, V* out) {  // out = h A v
  out[0] = h * v[1];
  out[1] = h * ((-c.inv_sens_TT[i]) * v[0] - (c.sens_2dT[i] * c.inv_sens_TT[i]) * v[1]);
}

template <class V>
SensorStepT<V> sensor_step_of(const ModelConstants& c, const V& h) {
  SensorStepT<V> m;
  for (int i = 0; i < N_SENSORS; ++i) {
    if (!(c.sens_T[i] > 0)) continue;
    for (int j = 0; j < 2; ++j) {  // column j of P by Horner's rule: e + H (e + H/2 (e + H/3 (e + H/4 e)))
      const V e[2] = {V(j == 0 ? 1.0 : 0.0), V(j == 1 ? 1.0 : 0.0)};
      V v[2] = {e[0], e[1]}, t[2];
      for (double q : {4.0, 3.0, 2.0, 1.0}) {
        lag_times(c, i, h, v, t);
        v[0] = e[0] + t[0] * (1.0 / q);
        v[1] = e[1] + t[1] * (1.0 / q);
      }
      m.P[i][j] = v[0];
      m.P[i][2 + j] = v[1];
    }
    const V b[2] = {V(0.0), V(c.inv_sens_TT[i])};
    V Hb[2], H2b[2], H3b[2];
    lag_times(c, i, h, b, Hb);
    lag_times(c, i, h, Hb, H2b);
    lag_times(c, i, h, H2b, H3b);
    const V h6 = h / 6.0;
    for (int r = 0; r < 2; ++r) {
      m.G[i][0][r] = h6 * (((b[r] + Hb[r]) + 0.5 * H2b[r]) + 0.25 * H3b[r]);
      m.G[i][1][r] = h6 * ((2.0 * b[r] + Hb[r]) + 0.5 * H2b[r]);
      m.G[i][2][r] = h6 * (2.0 * b[r] + Hb[r]);
      m.G[i][3][r] = h6 * b[r];
    }
  }
  return m;
}

// An arm angle with its sin and cos by qsincos: the anchor from which nearby angles' sin and cos
// follow by angle addition (qsincos_near).
template <class V>
struct AngleT {
  V a, s, c;
};

template <class V>
AngleT<V> angle_of(const V& a) {
  AngleT<V> r{a, a, a};
  qsincos(a, r.s, r.c);
  return r;
}

// One classic RK4 step of size h from t in the mode selected at its start (returned). The arm angles
// of the step's first three stages lie within 1.5 h |phi'| of the anchor (the previous step's last
// stage, or the step's start): their sin and cos follow from the anchor's by angle addition, and the
// last stage's, computed directly off the chain of dependent operations that runs from stage to stage,
// becomes the next step's anchor. So every sin and cos is one angle addition away from a direct one
// (no error accumulates from step to step), and the chain never waits for a direct one. Everything is
// inlined into the step (flatten): the constants stay in registers and the forces are never stored.
template <class V>
[[gnu::flatten]] ModeT<V> rk4_step_t(const ModelConstants& c, const MassT<V>& mass, const RoadsT<V>& roads, V* x,
                                     const V& t, const V& h, const V& u_act, AngleT<V>& anchor,
                                     const SensorStepT<V>& lags) {
  constexpr int NP = X_S_ACC;  // the plant's states; the sensor lags follow them
  InputsT<V> in0, inh, in1;
  road_step(roads, t, h, u_act, in0, inh, in1);
  V k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], xs[N_STATES];
  V y[4][N_SENSORS];  // the sensors' inputs at the four stages
  ForcesT<V> f;
  const AngleT<V> A = anchor;
  V s, co;
  qsincos_near(x[X_PHI], x[X_PHI] - A.a, A.s, A.c, s, co);
  const ModeT<V> m = select_mode_at(c, mass, x, s, co, in0, f);
  rhs_from_t(c, x, in0, f, k1, false);
  y[0][0] = f.z_C_ddot, y[0][1] = x[X_PHI], y[0][2] = x[X_ZC_DOT];
  const V hh = 0.5 * h;
  for (int i = 0; i < NP; ++i) xs[i] = x[i] + hh * k1[i];
  qsincos_near(xs[X_PHI], xs[X_PHI] - A.a, A.s, A.c, s, co);
  f = forces_in(c, mass, xs, s, co, inh, m, false);
  rhs_from_t(c, xs, inh, f, k2, false);
  y[1][0] = f.z_C_ddot, y[1][1] = xs[X_PHI], y[1][2] = xs[X_ZC_DOT];
  for (int i = 0; i < NP; ++i) xs[i] = x[i] + hh * k2[i];
  qsincos_near(xs[X_PHI], xs[X_PHI] - A.a, A.s, A.c, s, co);
  f = forces_in(c, mass, xs, s, co, inh, m, false);
  rhs_from_t(c, xs, inh, f, k3, false);
  y[2][0] = f.z_C_ddot, y[2][1] = xs[X_PHI], y[2][2] = xs[X_ZC_DOT];
  for (int i = 0; i < NP; ++i) xs[i] = x[i] + h * k3[i];
  anchor = angle_of(xs[X_PHI]);
  f = forces_in(c, mass, xs, anchor.s, anchor.c, in1, m, false);
  rhs_from_t(c, xs, in1, f, k4, false);
  y[3][0] = f.z_C_ddot, y[3][1] = xs[X_PHI], y[3][2] = xs[X_ZC_DOT];
  const V h6 = h / 6.0;
  for (int i = 0; i < NP; ++i) x[i] = x[i] + h6 * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
  for (int i = 0; i < N_SENSORS; ++i) {
    if (!(c.sens_T[i] > 0)) continue;  // no lag: the slots hold still
    const int k = X_S_ACC + 2 * i;
    const V* P = lags.P[i];
    V v = P[0] * x[k] + P[1] * x[k + 1], r = P[2] * x[k] + P[3] * x[k + 1];
    for (int j = 0; j < 4; ++j) {
      v = v + lags.G[i][j][0] * y[j][i];
      r = r + lags.G[i][j][1] * y[j][i];
    }
    x[k] = v;
    x[k + 1] = r;
  }
  // The rate limit holds the slope at its bound; a step may overshoot it by O(h).
  x[X_FACT_DOT] = select(x[X_FACT_DOT] > c.rate_max, V(c.rate_max), x[X_FACT_DOT]);
  x[X_FACT_DOT] = select(x[X_FACT_DOT] < -c.rate_max, V(-c.rate_max), x[X_FACT_DOT]);
  return m;
}

// n RK4 steps of size h from t0 (step k from t0 + k h), the anchor of the first the start's angle;
// returns the last step's mode. The scalar stepper and the lanes both step a segment between event
// instants by this, so a lane's anchors are the case's own.
template <class V>
ModeT<V> rk4_steps_t(const ModelConstants& c, const MassT<V>& mass, const RoadsT<V>& roads, V* x, const V& t0,
                     long n, const V& h, const V& u_act) {
  ModeT<V> m{MaskOf<V>(false), V(1.0), MaskOf<V>(true)};
  AngleT<V> anchor = angle_of(x[X_PHI]);
  const SensorStepT<V> lags = sensor_step_of(c, h);
  for (long k = 0; k < n; ++k)
    m = rk4_step_t(c, mass, roads, x, t0 + static_cast<double>(k) * h, h, u_act, anchor, lags);
  return m;
}

inline MassT<double> mass_of(const ModelConstants& c) { return {c.mC, c.mCW, c.mCg, c.inv_mCW}; }

inline Mode to_mode(const ModeT<double>& m) {
  Mode out;
  out.friction = m.stick ? FrictionMode::Stick : FrictionMode::Slip;
  out.slip_dir = m.dir > 0 ? 1 : -1;
  out.contact = m.contact;
  return out;
}
inline ModeT<double> from_mode(const Mode& m) {
  return {m.friction == FrictionMode::Stick, m.slip_dir > 0 ? 1.0 : -1.0, m.contact};
}

inline Forces to_forces(const ForcesT<double>& f) {
  Forces o;
  o.l_S = f.l_S;
  o.l_S_dot = f.l_S_dot;
  o.F_R = f.F_R;
  o.tyre_compression = f.tyre_compression;
  o.F_spring = f.F_spring;
  o.F_damper = f.F_damper;
  o.F_fric = f.F_fric;
  o.F_act = f.F_act;
  o.F_S = f.F_S;
  o.F_ext = f.F_ext;
  o.z_C_ddot = f.z_C_ddot;
  o.phi_ddot = f.phi_ddot;
  o.F_other = f.F_other;
  o.a_phi = f.a_phi;
  o.b_phi = f.b_phi;
  o.a_z = f.a_z;
  o.b_z = f.b_z;
  return o;
}

}  // namespace
}  // namespace qcar

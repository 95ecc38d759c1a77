// simulate_batch in SIMD lanes gives every case exactly the scalar stepper's result (every summary
// field and every recorded sample, bit for bit), on a batch whose cases sit in different modes at
// the same instants: stick and slip, lift-off and contact, a saturated actuator, different masses
// and roads, a case that diverges mid-batch and cases that settle early on the quiet road (so lanes
// are refilled at different ticks); for each friction law and a tabulated spring. And the kernel's
// own sin, cos and exp stay within 1.5 ulp of the x87 extended-precision results, and the RK4 stages'
// sin and cos by the angle-addition formula within 2.5e-16 of them; the fixed stepper's baseline and
// AVX2 builds agree bit for bit.
#include <cfloat>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "../src/lane_math.hpp"
#include "../src/stepper_isa.hpp"
#include "qcar/batch.hpp"
#include "rig.hpp"

using namespace qcar;

namespace {
double ulps(double got, long double want) {
  const long double w = std::fabs(want) > LDBL_MIN ? want : LDBL_MIN;
  const double ulp = std::ldexp(1.0, std::ilogb(static_cast<double>(w)) - 52);
  return static_cast<double>(std::fabs(static_cast<long double>(got) - want) / ulp);
}

void check_math() {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> angle(-8.0, 8.0), arg(-708.0, 709.0), small(-1.0, 1.0);
  double worst_s = 0, worst_c = 0, worst_e = 0;
  for (int i = 0; i < 400000; ++i) {
    const double x = i % 2 ? angle(rng) : small(rng);
    double s, c;
    qsincos(x, s, c);
    worst_s = std::max(worst_s, ulps(s, sinl(x)));
    worst_c = std::max(worst_c, ulps(c, cosl(x)));
    const double e = i % 2 ? arg(rng) : small(rng);
    worst_e = std::max(worst_e, ulps(qexp(e), expl(e)));
  }
  CHECK(worst_s <= 1.5 && worst_c <= 1.5 && worst_e <= 1.5, "sin %.3f, cos %.3f, exp %.3f ulp", worst_s, worst_c,
        worst_e);
  double s, c;
  qsincos(1e6, s, c);  // beyond the polynomials' reduction: libm
  CHECK(s == std::sin(1e6) && c == std::cos(1e6), "large argument");
  CHECK(qexp(-800.0) == 0.0 && std::isinf(qexp(800.0)) && std::isnan(qexp(std::nan(""))), "exp's ends");
}

bool same(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// The RK4 stages' sin and cos by the angle-addition formula (sincos_add, from the step start's a and
// the stage's offset d): within 2.5e-16 of the exact sin, cos of a + d for every |d| <= kNearMax, on a
// dense grid over [-4, 4] rad (every arm angle, and beyond), and within 4e-16 of qsincos(a + d); past
// kNearMax (and for NaN) qsincos_near is qsincos itself.
void check_near_sincos() {
  double worst_exact = 0, worst_direct = 0;
  const long n_a = 400000;
  for (long i = 0; i <= n_a; ++i) {
    const double a = -4.0 + 8.0 * static_cast<double>(i) / static_cast<double>(n_a);
    double s0, c0;
    qsincos(a, s0, c0);
    for (int j = -16; j <= 16; ++j) {
      // offsets up to the range's end, and a hair inside it off the grid
      const double phi = a + kNearMax * (static_cast<double>(j) / 16.0) * (1.0 - 1e-7 * static_cast<double>(i % 5));
      const double d = phi - a;
      double s, c, sd, cd;
      qsincos_near(phi, d, s0, c0, s, c);
      const long double exact = static_cast<long double>(a) + static_cast<long double>(d);
      worst_exact = std::max(worst_exact, static_cast<double>(std::max(fabsl(s - sinl(exact)), fabsl(c - cosl(exact)))));
      qsincos(phi, sd, cd);
      worst_direct = std::max(worst_direct, std::max(std::fabs(s - sd), std::fabs(c - cd)));
    }
  }
  CHECK(worst_exact <= 2.5e-16 && worst_direct <= 4e-16, "near sin/cos: %.3g from exact, %.3g from qsincos",
        worst_exact, worst_direct);
  for (double d : {1.0001 * kNearMax, -0.01, 0.5, std::nan("")}) {
    const double a = 1.2, phi = a + d;
    double s0, c0, s, c, sd, cd;
    qsincos(a, s0, c0);
    qsincos_near(phi, d, s0, c0, s, c);
    qsincos(phi, sd, cd);
    CHECK((same(s, sd) && same(c, cd)) || (std::isnan(d) && std::isnan(s) && std::isnan(c)),
          "past the near range (d = %g): qsincos", d);
  }
}

// The first difference between two records ("" when bit-identical).
std::string differs(const SimRecord& a, const SimRecord& b) {
#define QCAR_CMP(type, name, init, doc) \
  if (!(a.name == b.name)) return #name;
  QCAR_RUN_SUMMARY(QCAR_CMP)
#undef QCAR_CMP
  if (a.signals.size() != b.signals.size()) return "signal count";
  for (size_t i = 0; i < a.signals.size(); ++i) {
    if (a.signals[i].size() != b.signals[i].size()) return a.names[i] + " length";
    for (size_t k = 0; k < a.signals[i].size(); ++k)
      if (!same(a.signals[i][k], b.signals[i][k])) return a.names[i] + " at sample " + std::to_string(k);
  }
  return "";
}

// The fixed stepper's two builds (stepper_isa.hpp) give the same states and modes bit for bit, over
// segments of a rough road with stick, slip and lift-off.
void check_stepper_builds(const Params& p) {
  if (!cpu_has_avx2()) {
    std::printf("check_stepper_builds: skipped (no AVX2 on this CPU: one build only)\n");
    return;
  }
  const Model model(p, 45.0);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  Road road{0.0, 1e-3, std::vector<double>(1201, 0.0)};
  for (size_t i = 1; i < road.z.size(); ++i) road.z[i] = 0.99 * road.z[i - 1] + 0.004 * n01(rng);
  State a = model.trim_state(), b = a;
  a[X_PHI_DOT] = b[X_PHI_DOT] = 0.5;
  long differ = 0;
  for (int seg = 0; seg < 200; ++seg) {
    const double t0 = 5e-3 * seg, u = 400.0 * std::sin(seg * 0.3);
    const Mode ma = rk4_steps_generic(model.constants(), road, a.data(), t0, 50, 1e-4, u);
    const Mode mb = rk4_steps_avx2(model.constants(), road, b.data(), t0, 50, 1e-4, u);
    for (int j = 0; j < N_STATES; ++j) differ += !same(a[j], b[j]);
    differ += ma.friction != mb.friction || ma.slip_dir != mb.slip_dir || ma.contact != mb.contact;
  }
  CHECK(differ == 0 && a.allFinite(), "the stepper's baseline and AVX2 builds differ (%ld values)", differ);
}

struct Mix {
  bool stick = false, slip = false, lifted = false, diverged = false, saturated = false, settled_early = false;
};

Mix run_mix(const char* what, const Params& p, double settle) {
  std::vector<Road> roads;
  const double dt = 1e-3;
  // a rough random road, a bump that throws the wheel off the road, and a flat road
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  Road rough{0.0, dt, std::vector<double>(1601, 0.0)};
  for (size_t i = 1; i < rough.z.size(); ++i) rough.z[i] = 0.995 * rough.z[i - 1] + 0.002 * n01(rng);
  Road bump{0.0, dt, std::vector<double>(1601, 0.0)};
  for (size_t i = 0; i < bump.z.size(); ++i) {
    const double t = static_cast<double>(i) * dt;
    if (t > 0.2 && t < 0.3) bump.z[i] = 0.06 * std::sin(qcar_test::kPi * (t - 0.2) / 0.1);
  }
  Road flat{0.0, dt, std::vector<double>(1601, 0.0)};
  roads = {rough, bump, flat};
  const std::vector<std::shared_ptr<Controller>> ctrls = {
      std::make_shared<VelocityFeedback>(-3000.0),   // damped
      std::make_shared<VelocityFeedback>(-60000.0),  // saturates the actuator
      std::make_shared<VelocityFeedback>(40000.0),   // positive feedback: diverges
  };
  std::vector<BatchCase> cases;
  const double masses[] = {35.0, 45.0, 80.0, 125.0};
  for (double m : masses)
    for (int r = 0; r < 3; ++r)
      for (int c = -1; c < 3; ++c) cases.push_back({m, r, c});
  LoopOptions o;
  o.seed = 11;
  const double t_end = 1.5;
  const std::vector<SimRecord> ref = simulate_batch(p, cases, roads, ctrls, t_end, o, 1, 1, settle, {}, 1);
  Mix mix;
  for (const SimRecord& r : ref) {
    const auto& names = r.names;
    for (size_t i = 0; i < names.size(); ++i) {
      for (double v : r.signals[i]) {
        if (names[i] == "stick") (v > 0.5 ? mix.stick : mix.slip) = true;
        if (names[i] == "contact" && v < 0.5) mix.lifted = true;
        if (names[i] == "F_cmd" && std::fabs(v) > p.actuator.force_max) mix.saturated = true;  // the drive clamps it
      }
    }
    mix.diverged |= r.ended == "diverged";
    mix.settled_early |= r.verdict == "settled" && r.t_quiet < settle;
  }
  std::vector<LaneIsa> isas = {LaneIsa::Portable};
  if (std::string(lane_isa_name()) == "avx2") isas.push_back(LaneIsa::Avx2);
  for (LaneIsa isa : isas) {
    for (int threads : {1, 2}) {
      const std::vector<SimRecord> got = simulate_batch(p, cases, roads, ctrls, t_end, o, threads, 1, settle, {}, 4, isa);
      for (size_t i = 0; i < cases.size(); ++i) {
        const std::string d = differs(got[i], ref[i]);
        CHECK(d.empty(), "%s, %s kernel, %d thread(s), case %zu (m_C %g, road %d, controller %d): %s differs", what,
              isa == LaneIsa::Avx2 ? "avx2" : "portable", threads, i, cases[i].m_C, cases[i].road, cases[i].controller,
              d.c_str());
      }
    }
  }
  return mix;
}
}  // namespace

int main() {
  check_math();
  check_near_sincos();

  Params p = qcar_test::paper_rig();
  check_stepper_builds(p);
  const Mix m = run_mix("stribeck", p, 4.0);
  CHECK(m.stick && m.slip && m.lifted && m.diverged && m.saturated && m.settled_early,
        "the batch mixes the modes: stick %d slip %d lift-off %d diverged %d saturated %d settled early %d", m.stick,
        m.slip, m.lifted, m.diverged, m.saturated, m.settled_early);

  Params coul = p;
  coul.friction.model = FrictionModel::CoulombViscous;
  coul.friction.T_strib = 0.0;
  coul.sensors.velocity.T = 0.0;  // sampled from the forces at the event instant
  coul.sensors.velocity.noise_std = 1e-3;  // one noise generator per case
  run_mix("coulomb, unlagged noisy sensor", coul, 0.0);

  Params strib0 = p;
  strib0.friction.T_strib = 0.0;  // the Stribeck level from the velocity at every evaluation
  run_mix("stribeck without lag", strib0, 0.0);

  Params lugre = p;
  lugre.friction.model = FrictionModel::LuGre;
  run_mix("lugre", lugre, 0.0);

  Params table = p;  // a tabulated (progressive) spring: evaluated lane by lane
  table.strut.spring.x = {-0.05, 0.0, 0.03, 0.06, 0.09};
  table.strut.spring.f = {-1600.0, 0.0, 1000.0, 2200.0, 4000.0};
  table.strut.free_length = calibrate_free_length(table, 45.0, 75.0 * qcar_test::kPi / 180.0);
  table.tyre.lift_off = false;
  run_mix("tabulated spring, no lift-off", table, 0.0);

  return qcar_test::report("test_lanes");
}

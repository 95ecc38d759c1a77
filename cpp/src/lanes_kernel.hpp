// The lane kernels' body, for a lane type V defined by the including file (before this header).
// Private header, anonymous namespace: see lane_math.hpp.
#pragma once
#include "lanes.hpp"
#include "plant_kernel.hpp"

namespace qcar {
namespace {

template <class V>
void integrate_lanes_t(const LaneSlot* s, long n) {
  constexpr int N = LaneTraits<V>::N;
  static_assert(N == kLanes, "one slot per lane");
  const ModelConstants& c = *s[0].constants;
  MassT<V> mass{0.0, 0.0, 0.0, 0.0};
  V x[N_STATES], t0 = 0.0, h = 0.0, u = 0.0;
  for (int j = 0; j < N_STATES; ++j) x[j] = 0.0;
  const Road* roads[N];
  for (int i = 0; i < N; ++i) {
    const ModelConstants& ci = *s[i].constants;
    set_lane(mass.mC, i, ci.mC);
    set_lane(mass.mCW, i, ci.mCW);
    set_lane(mass.mCg, i, ci.mCg);
    set_lane(mass.inv_mCW, i, ci.inv_mCW);
    for (int j = 0; j < N_STATES; ++j) set_lane(x[j], i, s[i].x[j]);
    set_lane(t0, i, s[i].t0);
    set_lane(h, i, s[i].h);
    set_lane(u, i, s[i].u_act);
    roads[i] = s[i].road;
  }
  const RoadsT<V> rv = roads_of<V>(roads);
  const ModeT<V> m = rk4_steps_t(c, mass, rv, x, t0, n, h, u);
  for (int i = 0; i < N; ++i) {
    for (int j = 0; j < N_STATES; ++j) s[i].x[j] = lane(x[j], i);
    Mode& out = *s[i].mode;
    out.friction = mask_lane(m.stick, i) ? FrictionMode::Stick : FrictionMode::Slip;
    out.slip_dir = lane(m.dir, i) > 0 ? 1 : -1;
    out.contact = mask_lane(m.contact, i);
  }
}

}  // namespace
}  // namespace qcar

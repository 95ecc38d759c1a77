// Several cases of a batch stepped by the fixed stepper at once, one per SIMD lane. The lane
// kernels (lanes_avx2.cpp for CPUs with AVX2, lanes_portable.cpp for any x86-64 CPU) run the same
// plant_kernel.hpp code as the scalar stepper, so each lane's result is the scalar one exactly.
#pragma once
#include "qcar/plant.hpp"
#include "qcar/road.hpp"

namespace qcar {

constexpr int kLanes = 4;

// One case's share of a lane step: n RK4 steps of size h from t0 at a constant actuator input,
// the state updated in place and the mode of the last step written to *mode. The lanes of one
// call share the model's parameters (all but the chassis mass) and n.
struct LaneSlot {
  double* x;  // N_STATES values
  double t0, h, u_act;
  const Road* road;
  const ModelConstants* constants;
  Mode* mode;
};

using LaneKernel = void (*)(const LaneSlot* slots, long n);
void integrate_lanes_avx2(const LaneSlot* slots, long n);
void integrate_lanes_portable(const LaneSlot* slots, long n);

}  // namespace qcar

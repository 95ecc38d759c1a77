// Many independent simulations (gain x mass x road grids) in parallel threads, and, with the fixed
// stepper, several cases per thread at once in SIMD lanes.
#pragma once
#include <functional>
#include <memory>
#include <vector>

#include "qcar/simulation.hpp"

namespace qcar {

struct BatchCase {
  double m_C;
  int road;        // index into the roads
  int controller;  // index into the controllers, -1 for passive
};

// The lane kernel: AVX2 where the CPU has it (Auto), or the portable one (any x86-64 CPU). Both
// give every case exactly the scalar stepper's result.
enum class LaneIsa { Auto, Avx2, Portable };
// The kernel Auto picks on this CPU: "avx2" or "portable".
const char* lane_isa_name(LaneIsa isa = LaneIsa::Auto);

// Runs every case (summary metrics only unless record_every > 0); results in case order.
// progress(done, total) is called from the calling thread as cases finish (may be empty).
// lanes: 1 steps one case at a time per thread (the reference); 4 steps four cases of a thread at
// once in SIMD lanes (the fixed stepper only: CVODE runs one case at a time). The results are the
// same either way, bit for bit.
std::vector<SimRecord> simulate_batch(const Params& p, const std::vector<BatchCase>& cases,
                                      const std::vector<Road>& roads,
                                      const std::vector<std::shared_ptr<Controller>>& controllers, double t_end,
                                      const LoopOptions& opt, int threads, int record_every, double settle,
                                      const std::function<bool(long, long)>& progress, int lanes = 4,
                                      LaneIsa isa = LaneIsa::Auto);

}  // namespace qcar

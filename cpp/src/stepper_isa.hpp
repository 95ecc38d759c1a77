// The fixed stepper's n steps (RK4Stepper::steps) in two builds of the same kernel: the baseline
// x86-64 one and one compiled for AVX2 (VEX-encoded scalar arithmetic: three-operand instructions,
// fewer register copies), chosen where the CPU has AVX2. Neither contracts to fused multiply-adds,
// so both do the same IEEE operations in the same order and give the same results bit for bit
// (test_lanes).
#pragma once
#include "qcar/plant.hpp"
#include "qcar/road.hpp"

namespace qcar {

inline bool cpu_has_avx2() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

Mode rk4_steps_generic(const ModelConstants& c, const Road& road, double* x, double t0, long n, double h,
                       double u_act);
Mode rk4_steps_avx2(const ModelConstants& c, const Road& road, double* x, double t0, long n, double h,
                    double u_act);

}  // namespace qcar

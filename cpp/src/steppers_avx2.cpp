// The fixed stepper's kernel compiled for AVX2 by the pragma below whatever the build's flags, and
// called only where the CPU has AVX2 (steppers.cpp). No FMA: see stepper_isa.hpp.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "qcar/plant.hpp"
#include "qcar/road.hpp"
#include "stepper_isa.hpp"

#pragma GCC push_options
#pragma GCC target("avx2")

#include "plant_kernel.hpp"

namespace qcar {

Mode rk4_steps_avx2(const ModelConstants& c, const Road& road, double* x, double t0, long n, double h,
                    double u_act) {
  const Road* r = &road;
  const RoadsT<double> roads{&r, road.t0, road.dt, 1.0 / road.dt};
  return to_mode(rk4_steps_t(c, mass_of(c), roads, x, t0, n, h, u_act));
}

}  // namespace qcar

#pragma GCC pop_options

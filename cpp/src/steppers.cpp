#include "qcar/steppers.hpp"

#include "plant_kernel.hpp"
#include "stepper_isa.hpp"

namespace qcar {

Mode rk4_steps_generic(const ModelConstants& c, const Road& road, double* x, double t0, long n, double h,
                       double u_act) {
  const Road* r = &road;
  const RoadsT<double> roads{&r, road.t0, road.dt, 1.0 / road.dt};
  return to_mode(rk4_steps_t(c, mass_of(c), roads, x, t0, n, h, u_act));
}

Mode RK4Stepper::steps(State& x, double t0, long n, double h, double u_act) const {
  static const bool avx2 = cpu_has_avx2();
  return (avx2 ? rk4_steps_avx2 : rk4_steps_generic)(model_.constants(), road_, x.data(), t0, n, h, u_act);
}

}  // namespace qcar

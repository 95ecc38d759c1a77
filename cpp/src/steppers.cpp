#include "qcar/steppers.hpp"

#include "plant_kernel.hpp"

namespace qcar {

Mode RK4Stepper::step(State& x, double t, double h, double u_act) const {
  const ModelConstants& c = model_.constants();
  const Road* road = &road_;
  const RoadsT<double> roads{&road, road_.t0, road_.dt, 1.0 / road_.dt};
  return to_mode(rk4_step_t(c, mass_of(c), roads, x.data(), t, h, u_act));
}

}  // namespace qcar

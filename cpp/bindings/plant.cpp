// qcar._plant: thin pybind11 conversions of the C++ plant, loop and batch API. No logic here.
// The structs' attributes are generated from their declare-once member lists (fields.hpp).
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "callback_controller.hpp"
#include "qcar/batch.hpp"
#include "qcar/controllers.hpp"
#include "qcar/friction.hpp"
#include "qcar/kinematics.hpp"
#include "qcar/plant.hpp"
#include "qcar/simulation.hpp"

namespace py = pybind11;
using namespace qcar;

// A struct's members as Python attributes (read-write for parameters, read-only for results),
// and their names, in declaration order, as the class attribute FIELDS (what Python walks).
#define QCAR_BIND_READWRITE(type, name, init, doc) cls.def_readwrite(#name, &Bound::name, doc);
#define QCAR_BIND_READONLY(type, name, init, doc) cls.def_readonly(#name, &Bound::name, doc);
#define QCAR_BIND_FORCE(name, doc) cls.def_readonly(#name, &Bound::name, doc);
#define QCAR_FORCE_NAME(name, doc) #name,
#define QCAR_BIND_PARAMS(S, LIST)                           \
  [&]() {                                                   \
    using Bound = S;                                        \
    py::class_<S> cls(m, #S);                               \
    cls.def(py::init<>());                                  \
    LIST(QCAR_BIND_READWRITE)                               \
    cls.attr("FIELDS") = names({LIST(QCAR_FIELD_NAME)});    \
    return cls;                                             \
  }()

namespace {
py::tuple names(std::vector<std::string> v) { return py::tuple(py::cast(std::move(v))); }

// The record's signals as numpy arrays over its own memory (no copy; each array keeps the record alive).
py::dict record_signals(py::object self) {
  const SimRecord& r = self.cast<const SimRecord&>();
  py::dict signals;
  for (size_t i = 0; i < r.names.size(); ++i)
    signals[py::str(r.names[i])] =
        py::array_t<double>({static_cast<py::ssize_t>(r.signals[i].size())}, {sizeof(double)}, r.signals[i].data(), self);
  return signals;
}

Inputs make_inputs(double z_R, double z_R_dot, double u_act) { return Inputs{z_R, z_R_dot, u_act}; }

Mode make_mode(int friction, int slip_dir, bool contact) {
  Mode m;
  m.friction = friction ? FrictionMode::Stick : FrictionMode::Slip;
  m.slip_dir = slip_dir;
  m.contact = contact;
  return m;
}

LoopOptions make_options(double Ts, double dt, const std::string& solver, double rtol, double atol, uint64_t seed,
                         const std::array<double, 4>& initial = {0.0, 0.0, 0.0, 0.0}) {
  LoopOptions o;
  o.initial_offset = initial;
  o.Ts = Ts;
  o.dt = dt;
  if (solver == "fixed") o.solver = Solver::Fixed;
  else if (solver == "cvode") o.solver = Solver::Cvode;
  else throw std::invalid_argument("solver = '" + solver + "' is not one of 'fixed', 'cvode'");
  o.rtol = rtol;
  o.atol = atol;
  o.seed = seed;
  return o;
}
}  // namespace

void bind_lockstep(py::module_& m);  // lockstep.cpp

PYBIND11_MODULE(_plant, m) {
  m.doc() = "qcar's C++ plant: nonlinear quarter-car rig, steppers, controller loop, batch";
  py::register_local_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::logic_error& e) {  // invalid_argument, out_of_range: the caller's mistake
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });

  QCAR_BIND_PARAMS(Characteristic, QCAR_CHARACTERISTIC_FIELDS)
      .def("prepare", &Characteristic::prepare)
      .def("eval", &Characteristic::eval)
      .def("deriv", &Characteristic::deriv)
      .def("integral", &Characteristic::integral)
      .def("inverse", &Characteristic::inverse);
  QCAR_BIND_PARAMS(Geometry, QCAR_GEOMETRY_FIELDS);
  QCAR_BIND_PARAMS(Tyre, QCAR_TYRE_FIELDS);
  QCAR_BIND_PARAMS(Strut, QCAR_STRUT_FIELDS);
  py::enum_<FrictionModel>(m, "FrictionModel")
      .value("none", FrictionModel::None)
      .value("coulomb_viscous", FrictionModel::CoulombViscous)
      .value("stribeck", FrictionModel::Stribeck)
      .value("lugre", FrictionModel::LuGre);
  QCAR_BIND_PARAMS(Friction, QCAR_FRICTION_FIELDS);
  QCAR_BIND_PARAMS(Actuator, QCAR_ACTUATOR_FIELDS);
  QCAR_BIND_PARAMS(Sensor, QCAR_SENSOR_FIELDS);
  QCAR_BIND_PARAMS(Sensors, QCAR_SENSORS_FIELDS);
  QCAR_BIND_PARAMS(Params, QCAR_PARAMS_FIELDS).def("validate", &Params::validate);

  {
    using Bound = Forces;
    py::class_<Forces> cls(m, "Forces");
    QCAR_FORCES_FIELDS(QCAR_BIND_FORCE)
    cls.attr("FIELDS") = names({QCAR_FORCES_FIELDS(QCAR_FORCE_NAME)});
  }
  {
    using Bound = SimRecord;
    py::class_<SimRecord> cls(m, "SimRecord");
    QCAR_RUN_SUMMARY(QCAR_BIND_READONLY)
    cls.def_property_readonly("signals", &record_signals, "signals by name (numpy arrays over the record)");
    cls.attr("SUMMARY") = names({QCAR_RUN_SUMMARY(QCAR_FIELD_NAME)});
    cls.attr("TABLE") = names({QCAR_RUN_TABLE(QCAR_FIELD_NAME)});
  }
  m.attr("SIGNALS") = names(signal_names());
  {
    const VerdictOptions v;  // the run verdict's thresholds (verdict.hpp), for the docs and the checks
    py::dict d;
    d["window"] = v.window;
    d["hop"] = v.hop;
    d["floor"] = v.floor;
    d["cycle_rate"] = v.cycle_rate;
    d["min_quiet"] = QuietJudge::min_quiet(v);
    m.attr("VERDICT_OPTIONS") = d;
  }

  py::class_<Trim>(m, "Trim")
      .def_readonly("m_C", &Trim::m_C)
      .def_readonly("phi0", &Trim::phi0)
      .def_readonly("l_S0", &Trim::l_S0)
      .def_readonly("F_S0", &Trim::F_S0)
      .def_readonly("z_C0", &Trim::z_C0)
      .def_readonly("F_R0", &Trim::F_R0)
      .def_readonly("z_W0", &Trim::z_W0);
  m.def("equilibrium", &equilibrium, py::arg("params"), py::arg("m_C"));
  m.def("calibrate_free_length", &calibrate_free_length, py::arg("params"), py::arg("m_ref"), py::arg("phi_ref"));
  m.def("strut_length", &strut_length, py::arg("geometry"), py::arg("phi"));
  m.attr("N_STATES") = static_cast<int>(N_STATES);

  py::class_<Model>(m, "Model")
      .def(py::init<const Params&, double>(), py::arg("params"), py::arg("m_C"))
      .def_property_readonly("trim", &Model::trim)
      .def("trim_state", &Model::trim_state)
      .def("select_mode",
           [](const Model& md, const State& x, double z_R, double z_R_dot, double u_act) {
             const Mode mo = md.select_mode(x, make_inputs(z_R, z_R_dot, u_act));
             return py::make_tuple(mo.friction == FrictionMode::Stick ? 1 : 0, mo.slip_dir, mo.contact);
           },
           py::arg("x"), py::arg("z_R") = 0.0, py::arg("z_R_dot") = 0.0, py::arg("u_act") = 0.0)
      .def(
          "rhs",
          [](const Model& md, const State& x, double z_R, double z_R_dot, double u_act, int friction, int slip_dir,
             bool contact) {
            State dx;
            md.rhs(x, make_inputs(z_R, z_R_dot, u_act), make_mode(friction, slip_dir, contact), dx);
            return dx;
          },
          py::arg("x"), py::arg("z_R") = 0.0, py::arg("z_R_dot") = 0.0, py::arg("u_act") = 0.0,
          py::arg("friction") = 0, py::arg("slip_dir") = 1, py::arg("contact") = true)
      .def(
          "forces",
          [](const Model& md, const State& x, double z_R, double z_R_dot, double u_act, int friction, int slip_dir,
             bool contact) {
            return md.forces(x, make_inputs(z_R, z_R_dot, u_act), make_mode(friction, slip_dir, contact));
          },
          py::arg("x"), py::arg("z_R") = 0.0, py::arg("z_R_dot") = 0.0, py::arg("u_act") = 0.0,
          py::arg("friction") = 0, py::arg("slip_dir") = 1, py::arg("contact") = true)
      .def("energy", &Model::energy, py::arg("x"), py::arg("z_R") = 0.0);

  py::class_<Road>(m, "Road")
      .def(py::init([](double t0, double dt, std::vector<double> z) { return Road{t0, dt, std::move(z)}; }),
           py::arg("t0"), py::arg("dt"), py::arg("z"))
      .def_readonly("t0", &Road::t0)
      .def_readonly("dt", &Road::dt)
      .def_property_readonly("t_end", &Road::t_end)
      .def("eval", [](const Road& r, double t) {
        double z, zd;
        r.eval(t, z, zd);
        return py::make_tuple(z, zd);
      });

  py::class_<Controller, std::shared_ptr<Controller>>(m, "Controller")
      .def("update", [](Controller& c, const SensorVector& y) { return c.update(y); })
      .def("reset", &Controller::reset);
  py::class_<VelocityFeedback, Controller, std::shared_ptr<VelocityFeedback>>(m, "VelocityFeedback")
      .def(py::init<double>(), py::arg("R"))
      .def_property_readonly("R", &VelocityFeedback::gain);
  py::class_<DiscreteStateSpace, Controller, std::shared_ptr<DiscreteStateSpace>>(m, "DiscreteStateSpace")
      .def(py::init<Eigen::MatrixXd, Eigen::MatrixXd, Eigen::MatrixXd, Eigen::MatrixXd, SensorVector>(),
           py::arg("A"), py::arg("B"), py::arg("C"), py::arg("D"), py::arg("y_trim"))
      .def_property_readonly("state", &DiscreteStateSpace::state);

  py::class_<CallbackController, Controller, std::shared_ptr<CallbackController>>(m, "CallbackController")
      .def(py::init<py::object>(), py::arg("factory"),
           "factory() -> an object with update(y) -> float and reset(); one per run");

  py::class_<PlantLoop>(m, "PlantLoop")
      .def(py::init([](const Params& p, double m_C, Road road, double Ts, double dt, const std::string& solver,
                       double rtol, double atol, uint64_t seed) {
             return new PlantLoop(p, m_C, std::move(road), make_options(Ts, dt, solver, rtol, atol, seed));
           }),
           py::arg("params"), py::arg("m_C"), py::arg("road"), py::arg("Ts"), py::arg("dt"), py::arg("solver"),
           py::arg("rtol"), py::arg("atol"), py::arg("seed"))
      .def_property_readonly("k", &PlantLoop::k)
      .def_property_readonly("t", &PlantLoop::t)
      .def("sensors", [](const PlantLoop& l) { return l.sensors(); })
      .def("trim_outputs", &PlantLoop::trim_outputs)
      .def("tick", &PlantLoop::tick, py::arg("F_cmd"))
      .def_property_readonly("state", [](const PlantLoop& l) { return State(l.state()); })
      .def("forces", [](const PlantLoop& l) { return l.forces(); })
      .def("hold_road", &PlantLoop::hold_road)
      .def_property_readonly("z_R", [](const PlantLoop& l) { return l.inputs().z_R; })
      .def_property_readonly("u_act", [](const PlantLoop& l) { return l.inputs().u_act; })
      .def_property_readonly("trim", [](const PlantLoop& l) { return l.model().trim(); })
      .def_property_readonly("ended", &PlantLoop::ended)
      .def_property_readonly("reason", &PlantLoop::reason);

  m.def(
      "simulate",
      [](const Params& p, double m_C, const Road& road, std::shared_ptr<Controller> ctrl, double t_end, double Ts,
         double dt, const std::string& solver, double rtol, double atol, uint64_t seed, int record_every,
         const std::array<double, 4>& initial, double settle) {
        const LoopOptions o = make_options(Ts, dt, solver, rtol, atol, seed, initial);
        SimRecord r;
        {
          py::gil_scoped_release release;
          r = simulate(p, m_C, road, ctrl.get(), t_end, o, record_every, settle);
        }
        return r;
      },
      py::arg("params"), py::arg("m_C"), py::arg("road"), py::arg("controller"), py::arg("t_end"), py::arg("Ts"),
      py::arg("dt"), py::arg("solver"), py::arg("rtol"), py::arg("atol"), py::arg("seed"), py::arg("record_every"),
      py::arg("initial"), py::arg("settle"));
  m.def("friction_response", &friction_response, py::arg("friction"), py::arg("t"), py::arg("v"),
        "Friction force along a prescribed sliding-velocity history (NaN inside a stick window).");
  m.def("stribeck_level", &stribeck_level, py::arg("friction"), py::arg("v"));

  m.def(
      "simulate_batch",
      [](const Params& p, const std::vector<double>& masses, const std::vector<int>& road_idx,
         const std::vector<int>& ctrl_idx, const std::vector<Road>& roads,
         const std::vector<std::shared_ptr<Controller>>& ctrls, double t_end, double Ts, double dt,
         const std::string& solver, double rtol, double atol, uint64_t seed, int threads, int record_every,
         double settle, py::object progress, int lanes, const std::string& isa) {
        LaneIsa lane_isa = LaneIsa::Auto;
        if (isa == "avx2") lane_isa = LaneIsa::Avx2;
        else if (isa == "portable") lane_isa = LaneIsa::Portable;
        else if (isa != "auto") throw std::invalid_argument("isa = '" + isa + "' is not one of 'auto', 'avx2', 'portable'");
        if (masses.size() != road_idx.size() || masses.size() != ctrl_idx.size())
          throw std::invalid_argument("masses, road and controller indices must have the same length");
        std::vector<BatchCase> cases(masses.size());
        for (size_t i = 0; i < cases.size(); ++i) cases[i] = {masses[i], road_idx[i], ctrl_idx[i]};
        const LoopOptions o = make_options(Ts, dt, solver, rtol, atol, seed);
        // The callback runs on this thread with the GIL re-acquired; a Python error in it (or
        // Ctrl-C) cancels the workers and is re-raised once they have joined.
        std::unique_ptr<py::error_already_set> pending;
        std::function<bool(long, long)> cb = [&](long done, long total) {
          py::gil_scoped_acquire acquire;
          try {
            if (PyErr_CheckSignals() != 0) throw py::error_already_set();
            if (!progress.is_none()) progress(done, total);
          } catch (py::error_already_set& e) {
            pending = std::make_unique<py::error_already_set>(std::move(e));
            return false;
          }
          return true;
        };
        std::vector<SimRecord> out;
        try {
          py::gil_scoped_release release;
          out = simulate_batch(p, cases, roads, ctrls, t_end, o, threads, record_every, settle, cb, lanes, lane_isa);
        } catch (const std::runtime_error&) {
          if (pending) throw std::move(*pending);
          throw;
        }
        return out;
      },
      py::arg("params"), py::arg("masses"), py::arg("road_idx"), py::arg("ctrl_idx"), py::arg("roads"),
      py::arg("controllers"), py::arg("t_end"), py::arg("Ts"), py::arg("dt"), py::arg("solver"), py::arg("rtol"),
      py::arg("atol"), py::arg("seed"), py::arg("threads"), py::arg("record_every"), py::arg("settle"),
      py::arg("progress"), py::arg("lanes") = 4, py::arg("isa") = "auto");
  m.def("lane_isa", []() { return std::string(lane_isa_name()); },
        "The SIMD kernel simulate_batch's lanes use on this CPU: 'avx2' or 'portable'.");
  bind_lockstep(m);
}

// qcar._plant.LockstepCycle: the steady operational cycle of an in-process lockstep HIL session
// (qcar.hil.fastcycle) run for many ticks in one call. Python stays the definition of every
// step: the frame layouts, scales, ranges and CRC rules come from the DBC through cantools
// (handed over as numbers), and every check here is the condition under which Python's nodes
// take their plain path. Where a tick would take any other path, the call returns before it
// (nothing of it done) or, for the two things only known half way through a tick (the plant
// left its range, the controller's output is not a valid command), at that point with what
// Python needs to finish the tick itself.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <memory>
#include <string>
#include <vector>

#include "qcar/controllers.hpp"
#include "qcar/simulation.hpp"

namespace py = pybind11;
using namespace qcar;

namespace {

// One DBC signal of a little-endian integer frame: cantools' linear or identity conversion.
struct Signal {
  int start = 0, length = 0;
  bool is_signed = false, identity = false;
  double scale = 1.0, offset = 0.0, lo = 0.0, hi = 0.0;
  double raw_lo = 0.0, raw_hi = 0.0;
  uint64_t mask = 0;

  // The generated encoder's line: range check, round half to even (Python's round), field fit.
  bool encode(double v, uint64_t& packed) const {
    if (!(lo <= v && v <= hi)) return false;
    const double q = identity ? v : (offset == 0.0 ? v / scale : (v - offset) / scale);
    const double r = std::nearbyint(q);
    if (!(raw_lo <= r && r <= raw_hi)) return false;
    packed |= (static_cast<uint64_t>(static_cast<int64_t>(r)) & mask) << start;
    return true;
  }
  // The generated reader's line: the field, two's complement, scaled, range check.
  bool decode(uint64_t packed, double& v) const {
    const uint64_t u = (packed >> start) & mask;
    int64_t r = static_cast<int64_t>(u);
    if (is_signed && (u >> (length - 1)) & 1u) r -= static_cast<int64_t>(mask) + 1;
    const double rd = static_cast<double>(r);
    v = identity ? rd : (offset == 0.0 && scale > 0.0 ? rd * scale : rd * scale + offset);
    return lo <= v && v <= hi;
  }
};

struct Frame {
  int id = 0, length = 0;
  bool crc = false;
  int crc_seed = 0;
  std::vector<Signal> signals;
};

struct Layout {
  Frame sync, sensors, status, command;
  std::array<uint8_t, 256> table{};

  int e2e(const Frame& f, uint64_t packed) const {
    int c = f.crc_seed;
    for (int i = 1; i < f.length; ++i) c = table[c ^ static_cast<int>((packed >> (8 * i)) & 0xFF)];
    return c ^ 0xFF;
  }
  bool pack(const Frame& f, const double* values, uint64_t& packed) const {
    packed = 0;
    for (size_t i = 0; i < f.signals.size(); ++i)
      if (!f.signals[i].encode(values[i], packed)) return false;
    if (f.crc) packed = (packed & ~uint64_t{0xFF}) | static_cast<uint64_t>(e2e(f, packed));
    return true;
  }
  bool read(const Frame& f, uint64_t packed, double* values) const {
    if (f.crc && static_cast<int>(packed & 0xFF) != e2e(f, packed)) return false;
    for (size_t i = 0; i < f.signals.size(); ++i)
      if (!f.signals[i].decode(packed, values[i])) return false;
    return true;
  }
};

Signal signal_of(const py::tuple& t) {
  Signal s;
  s.start = t[0].cast<int>();
  s.length = t[1].cast<int>();
  s.is_signed = t[2].cast<bool>();
  s.identity = t[3].cast<bool>();
  s.scale = t[4].cast<double>();
  s.offset = t[5].cast<double>();
  s.lo = t[6].cast<double>();
  s.hi = t[7].cast<double>();
  // up to 62 bits: every raw value of the field is then an exact double and fits an int64_t
  if (s.length < 1 || s.length > 62 || s.start < 0 || s.start + s.length > 64)
    throw std::invalid_argument("LockstepCycle: a signal's bit field must have 1..62 bits within 64");
  s.mask = (uint64_t{1} << s.length) - 1;
  s.raw_lo = s.is_signed ? -std::ldexp(1.0, s.length - 1) : 0.0;
  s.raw_hi = s.is_signed ? std::ldexp(1.0, s.length - 1) - 1.0 : static_cast<double>(s.mask);
  return s;
}

Frame frame_of(const py::tuple& t, size_t n_signals) {
  Frame f;
  f.id = t[0].cast<int>();
  f.length = t[1].cast<int>();
  f.crc = t[2].cast<bool>();
  f.crc_seed = t[3].cast<int>();
  for (auto s : t[4].cast<py::list>()) f.signals.push_back(signal_of(s.cast<py::tuple>()));
  if (f.length < 1 || f.length > 8 || f.signals.size() != n_signals || f.crc_seed < 0 || f.crc_seed > 255)
    throw std::invalid_argument("LockstepCycle: frame layout of an unexpected shape");
  return f;
}

// %.17g as Python's % formats a float (any NaN is "nan", never "-nan"). std::to_chars with a
// precision is specified as printf's conversion (the same digits), several times faster.
void put_g17(std::string& out, double v) {
  if (std::isnan(v)) {
    out.append("nan");
    return;
  }
  char buf[40];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 17);
  out.append(buf, r.ptr);
}

void put_row(std::string& out, const double* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (i) out.push_back(',');
    put_g17(out, v[i]);
  }
  out.push_back('\n');
}

double perf_counter() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);  // what time.perf_counter reads on Linux
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

}  // namespace

// The cycle's state, both nodes' counters: filled by Python before a run, read back after it.
struct CycleState {
  // the clock and the bus log's lockstep stamps (qcar.hil.logs.BusLog)
  long slot = 0;
  double log_t = 0.0, log_last = 0.0, log_first = 0.0, epoch = 0.0;
  long log_n = 0, frames = 0;
  // the plant node, its supervisor and drive
  long p_syncs = 0, p_ticks = 0, p_sensors_sent = 0, last_sync = 0;
  long last_alive = 0, accepted = 0;
  bool valid_this_cycle = false;
  double p_level = 0.0, target = 0.0, setpoint = 0.0;
  int statusword = 0, fault_code = 0;
  // the controller node
  long c_ticks = 0, c_cycles = 0, c_alive = 0, c_phase_cycles = 0;
  double c_level = 0.0;
  // the last tick's readings as decoded, and its drive status (controller side)
  double y_acc = 0.0, y_phi = 0.0, y_vel = 0.0, s_force = 0.0, reply_ms = 0.0;
  // a command frame sent but not yet received by the drive (its bytes), or none
  bool pending = false;
  uint64_t pending_data = 0;
  // where a run stopped half way through a tick: 0 none, 1 after the plant step, 2 after the
  // controller's update; with the values Python finishes it with
  int stage = 0;
  double u = 0.0, force = 0.0, s_acc = 0.0, s_phi = 0.0, s_vel = 0.0;
  std::array<double, 7> row{};  // z_C, z_C_dot, phi, phi_dot, F_act, z_R, F_tyre at t_k
  uint64_t sensor_data = 0;
};

class LockstepCycle {
 public:
  LockstepCycle(py::tuple frames, std::vector<int> table, double Ts, double force_limit, double leak, int counter_mod,
                int sync_max, int sync_jump, int cw_enable, double force_lo, double force_hi)
      : Ts_(Ts), force_limit_(force_limit), leak_(leak), counter_mod_(counter_mod), sync_max_(sync_max),
        sync_jump_(sync_jump), cw_enable_(cw_enable), force_lo_(force_lo), force_hi_(force_hi) {
    if (frames.size() != 4 || table.size() != 256) throw std::invalid_argument("LockstepCycle: 4 frames, 256 CRC entries");
    L_.sync = frame_of(frames[0].cast<py::tuple>(), 1);
    L_.sensors = frame_of(frames[1].cast<py::tuple>(), 5);
    L_.status = frame_of(frames[2].cast<py::tuple>(), 3);
    L_.command = frame_of(frames[3].cast<py::tuple>(), 4);
    for (int i = 0; i < 256; ++i) L_.table[i] = static_cast<uint8_t>(table[i]);
  }

  // Up to max_ticks steady ticks; returns the whole ticks done (a tick stopped half way,
  // state.stage != 0, is not counted) and the three texts: bus.log, plant and controller rows.
  py::tuple run(CycleState& s, PlantLoop& plant, Controller& ctrl, long max_ticks) {
    if (max_ticks < 0 || max_ticks > 1000000)
      throw std::invalid_argument("LockstepCycle.run: max_ticks must be in 0..1000000");
    std::string log, prow, crow;
    log.reserve(static_cast<size_t>(max_ticks) * 160 + 64);
    prow.reserve(static_cast<size_t>(max_ticks) * 300 + 64);
    crow.reserve(static_cast<size_t>(max_ticks) * 260 + 64);
    s.stage = 0;
    long done = 0;
    while (done < max_ticks && tick(s, plant, ctrl, log, prow, crow)) ++done;
    return py::make_tuple(done, py::str(log), py::str(prow), py::str(crow));
  }

 private:
  bool steady_sensors(const SensorVector& y, long k, uint64_t& packed, double* decoded) const {
    const double v[5] = {0.0, static_cast<double>(k % counter_mod_), y[0], y[1], y[2]};
    return L_.pack(L_.sensors, v, packed) && L_.read(L_.sensors, packed, decoded);
  }

  void log_frame(CycleState& s, std::string& out, int id, uint64_t data, int length, bool rx) {
    const double stamp = s.log_t + static_cast<double>(s.log_n < 999 ? s.log_n : 999) * 1e-6;
    if (stamp > s.log_last) s.log_last = stamp;
    double ts = s.epoch + s.log_last;
    s.log_n += 1;
    if (ts < s.log_first) ts = s.log_first;
    char buf[64];
    buf[0] = '(';
    const auto r = std::to_chars(buf + 1, buf + sizeof buf, ts, std::chars_format::fixed, 6);  // "%f"
    out.append(buf, r.ptr);
    const int n = std::snprintf(buf, sizeof buf, ") can0 %03X#", id);
    out.append(buf, static_cast<size_t>(n));
    static const char hex[] = "0123456789ABCDEF";
    for (int i = 0; i < length; ++i) {
      const int b = static_cast<int>((data >> (8 * i)) & 0xFF);
      out.push_back(hex[b >> 4]);
      out.push_back(hex[b & 0xF]);
    }
    out.append(rx ? " R\n" : " T\n");
    s.frames += 1;
  }

  static double leak(double level, double by) {
    const double l = level - by;
    return l > 0.0 ? l : 0.0;
  }

  // One tick, or false (nothing of it done, or stopped at a stage) where it would not be steady.
  bool tick(CycleState& s, PlantLoop& plant, Controller& ctrl, std::string& log, std::string& prow,
            std::string& crow) {
    // Everything this tick needs checked before anything of it is done (a road that ends before
    // t_{k+1}: the plant's error, raised by the Python nodes' tick with every earlier tick logged).
    if (plant.ended() || !plant.road_covers_next_tick()) return false;
    double cmd[4] = {0, 0, 0, 0};
    if (s.pending) {  // last tick's command, as the drive reads and checks it
      if (!L_.read(L_.command, s.pending_data, cmd)) return false;
      const long delta = (((static_cast<long>(cmd[1]) - s.last_alive) % counter_mod_) + counter_mod_) % counter_mod_;
      if (delta != 1 || static_cast<int>(cmd[2]) != cw_enable_ || !(-force_limit_ <= cmd[3] && cmd[3] <= force_limit_))
        return false;
    } else if (!s.valid_this_cycle) {
      return false;  // the watchdog counts this cycle
    }
    const long counter = s.slot % sync_max_ + 1;
    const long sync_delta = (((counter - s.last_sync) % sync_max_) + sync_max_) % sync_max_;
    if (!(1 <= sync_delta && sync_delta <= sync_jump_)) return false;
    uint64_t sync_data = 0;
    const double sync_v[1] = {static_cast<double>(counter)};
    if (!L_.pack(L_.sync, sync_v, sync_data)) return false;
    const long k = s.p_ticks;
    const SensorVector y = plant.sensors();
    uint64_t sensor_data = 0;
    double reading[5];
    if (!steady_sensors(y, k, sensor_data, reading)) return false;
    if (static_cast<long>(reading[1]) != s.c_ticks % counter_mod_) return false;  // the sample the controller expects

    // The drive takes the command (CommandSupervisor.check_command, Drive.latch).
    if (s.pending) {
      s.last_alive = static_cast<long>(cmd[1]);
      s.valid_this_cycle = true;
      s.accepted += 1;
      s.target = cmd[3];
      s.pending = false;
    }
    // SYNC k, logged by the controller; the bus log's cycle
    s.log_t = static_cast<double>(s.slot) * Ts_;
    s.log_n = 0;
    log_frame(s, log, L_.sync.id, sync_data, L_.sync.length, false);
    const double t_sync = perf_counter();
    // The plant node's cycle: the SYNC counter, the watchdog, the drive, the plant tick.
    s.last_sync = counter;
    s.p_syncs += 1;
    s.p_level = leak(s.p_level, leak_);
    s.valid_this_cycle = false;
    s.setpoint = s.target;
    const double force = s.setpoint;
    s.p_sensors_sent += 1;
    const State& x = plant.state();
    const Forces f = plant.forces();
    std::array<double, 7> row = {x[0], x[1], x[2], x[3], f.F_act, plant.inputs().z_R, f.F_R};
    plant.tick(force);
    s.p_ticks += 1;
    double f_act = std::isfinite(row[4]) ? row[4] : 0.0;
    f_act = f_act > force_hi_ ? force_hi_ : (f_act < force_lo_ ? force_lo_ : f_act);
    const double status_v[3] = {static_cast<double>(s.statusword), f_act, static_cast<double>(s.fault_code)};
    uint64_t status_data = 0;
    double status[3];
    if (plant.ended() || !L_.pack(L_.status, status_v, status_data) || !L_.read(L_.status, status_data, status)) {
      s.stage = 1;  // Python sends the sensor frame and finishes the plant's tick
      s.force = force;
      s.s_acc = y[0], s.s_phi = y[1], s.s_vel = y[2];
      s.row = row;
      s.sensor_data = sensor_data;
      return false;
    }
    {
      const double p[14] = {static_cast<double>(k), static_cast<double>(k) * Ts_, y[0], y[1], y[2], force,
                            row[0], row[1], row[2], row[3], row[4], row[5], row[6],
                            static_cast<double>(s.statusword)};
      put_row(prow, p, 14);
    }
    // The controller receives the sensor frame and the status (it logs both).
    log_frame(s, log, L_.sensors.id, sensor_data, L_.sensors.length, true);
    log_frame(s, log, L_.status.id, status_data, L_.status.length, true);
    s.y_acc = reading[2], s.y_phi = reading[3], s.y_vel = reading[4];
    s.s_force = status[1];
    s.reply_ms = (perf_counter() - t_sync) * 1e3;
    s.c_level = leak(s.c_level, leak_);
    s.c_phase_cycles += 1;
    const double u = ctrl.update(SensorVector{s.y_acc, s.y_phi, s.y_vel});
    uint64_t cmd_data = 0;
    const long alive = (s.c_alive + 1) % counter_mod_;
    const double cmd_v[4] = {0.0, static_cast<double>(alive), static_cast<double>(cw_enable_), u};
    if (!(-force_limit_ <= u && u <= force_limit_) || !L_.pack(L_.command, cmd_v, cmd_data)) {
      s.stage = 2;  // Python acts on this output (saturate and fault, or the encoder's error)
      s.u = u;
      return false;
    }
    {
      const double c[13] = {static_cast<double>(s.c_ticks), static_cast<double>(s.slot),
                            static_cast<double>(s.c_ticks) * Ts_, s.y_acc, s.y_phi, s.y_vel, 1.0, u,
                            static_cast<double>(cw_enable_), static_cast<double>(status[0]), s.s_force, s.reply_ms,
                            0.0};
      put_row(crow, c, 13);
    }
    s.c_ticks += 1;
    s.c_alive = alive;
    log_frame(s, log, L_.command.id, cmd_data, L_.command.length, false);
    s.pending = true;
    s.pending_data = cmd_data;
    s.c_cycles += 1;
    s.slot += 1;
    return true;
  }

  Layout L_;
  double Ts_, force_limit_, leak_;
  int counter_mod_, sync_max_, sync_jump_, cw_enable_;
  double force_lo_, force_hi_;
};

void bind_lockstep(py::module_& m) {
  py::class_<CycleState> st(m, "LockstepState");
  st.def(py::init<>());
#define QCAR_STATE_FIELD(name) st.def_readwrite(#name, &CycleState::name);
  QCAR_STATE_FIELD(slot) QCAR_STATE_FIELD(log_t) QCAR_STATE_FIELD(log_last) QCAR_STATE_FIELD(log_first)
  QCAR_STATE_FIELD(epoch) QCAR_STATE_FIELD(log_n) QCAR_STATE_FIELD(frames) QCAR_STATE_FIELD(p_syncs)
  QCAR_STATE_FIELD(p_ticks) QCAR_STATE_FIELD(p_sensors_sent) QCAR_STATE_FIELD(last_sync)
  QCAR_STATE_FIELD(last_alive) QCAR_STATE_FIELD(accepted) QCAR_STATE_FIELD(valid_this_cycle)
  QCAR_STATE_FIELD(p_level) QCAR_STATE_FIELD(target) QCAR_STATE_FIELD(setpoint) QCAR_STATE_FIELD(statusword)
  QCAR_STATE_FIELD(fault_code) QCAR_STATE_FIELD(c_ticks) QCAR_STATE_FIELD(c_cycles) QCAR_STATE_FIELD(c_alive)
  QCAR_STATE_FIELD(c_phase_cycles) QCAR_STATE_FIELD(c_level) QCAR_STATE_FIELD(y_acc) QCAR_STATE_FIELD(y_phi)
  QCAR_STATE_FIELD(y_vel) QCAR_STATE_FIELD(s_force) QCAR_STATE_FIELD(reply_ms) QCAR_STATE_FIELD(pending)
  QCAR_STATE_FIELD(pending_data) QCAR_STATE_FIELD(stage) QCAR_STATE_FIELD(u) QCAR_STATE_FIELD(force)
  QCAR_STATE_FIELD(s_acc) QCAR_STATE_FIELD(s_phi) QCAR_STATE_FIELD(s_vel) QCAR_STATE_FIELD(row)
  QCAR_STATE_FIELD(sensor_data)
#undef QCAR_STATE_FIELD
  py::class_<LockstepCycle>(m, "LockstepCycle")
      .def(py::init<py::tuple, std::vector<int>, double, double, double, int, int, int, int, double, double>(),
           py::arg("frames"), py::arg("crc_table"), py::arg("Ts"), py::arg("force_limit"), py::arg("leak"),
           py::arg("counter_mod"), py::arg("sync_max"), py::arg("sync_jump"), py::arg("cw_enable"),
           py::arg("force_lo"), py::arg("force_hi"))
      .def("run", &LockstepCycle::run, py::arg("state"), py::arg("plant"), py::arg("controller"),
           py::arg("max_ticks"));
}

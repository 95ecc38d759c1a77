#include "qcar/batch.hpp"

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>

#include "lanes.hpp"
#include "stepper_isa.hpp"

namespace qcar {

namespace {
LaneKernel lane_kernel(LaneIsa isa) {
  if (isa == LaneIsa::Avx2 && !cpu_has_avx2()) throw std::invalid_argument("this CPU has no AVX2");
  if (isa == LaneIsa::Portable || (isa == LaneIsa::Auto && !cpu_has_avx2())) return integrate_lanes_portable;
  return integrate_lanes_avx2;
}
}  // namespace

const char* lane_isa_name(LaneIsa isa) { return lane_kernel(isa) == integrate_lanes_avx2 ? "avx2" : "portable"; }

// Up to kLanes runs ticked together: each tick's integration segments (between the loop's event
// instants, the same for every run of a batch) run through the lane kernel, everything else
// (events, delay lines, sensors, controllers, metrics) per run as in PlantLoop::tick.
class LaneGroup {
 public:
  explicit LaneGroup(LaneKernel kernel) : kernel_(kernel) {}

  // One tick of each run in runs[] (nullptr: an empty lane). A run whose tick throws is reported
  // through failed(lane, error) and is not ticked further.
  template <class Fail>
  void tick(std::array<Run*, kLanes>& runs, Fail&& failed) {
    std::array<bool, kLanes> alive{};
    size_t segments = 0;
    for (int l = 0; l < kLanes; ++l) {
      if (!runs[l]) continue;
      try {
        runs[l]->before_tick();
        PlantLoop& loop = runs[l]->loop();
        loop.begin_tick(runs[l]->command());
        loop.start_tick();
        alive[l] = true;
        segments = loop.events_.size() + 1;
      } catch (const std::exception& e) {
        failed(l, e);
        runs[l] = nullptr;
      }
    }
    for (size_t s = 0; s < segments; ++s) {
      integrate_segment(runs, alive, s);
      for (int l = 0; l < kLanes; ++l)
        if (alive[l] && !runs[l]->loop().end_segment(s)) alive[l] = false;  // ended (diverged)
    }
    for (int l = 0; l < kLanes; ++l) {
      if (!runs[l]) continue;
      try {
        runs[l]->after_tick();
      } catch (const std::exception& e) {
        failed(l, e);
        runs[l] = nullptr;
      }
    }
  }

 private:
  // PlantLoop::integrate(t_prev_, segment_end(s)) for every live lane, lanes with the same number of
  // steps in one kernel call (at the same tick they all have the same).
  void integrate_segment(std::array<Run*, kLanes>& runs, const std::array<bool, kLanes>& alive, size_t s) {
    std::array<long, kLanes> n{};
    std::array<double, kLanes> h{}, t1{};
    std::array<bool, kLanes> pending{};
    for (int l = 0; l < kLanes; ++l) {
      if (!alive[l]) continue;
      PlantLoop& loop = runs[l]->loop();
      t1[l] = loop.segment_end(s);
      pending[l] = loop.fixed_steps_for(loop.t_prev_, t1[l], n[l], h[l]);
    }
    for (int first = 0; first < kLanes; ++first) {
      if (!pending[first]) continue;
      std::array<LaneSlot, kLanes> slots;
      std::array<int, kLanes> owner;
      for (int l = 0; l < kLanes; ++l) {
        owner[l] = (pending[l] && n[l] == n[first]) ? l : -1;
        const int src = owner[l] >= 0 ? l : first;  // an unused lane repeats a live one into scratch
        PlantLoop& loop = runs[src]->loop();
        if (owner[l] >= 0) {
          slots[l] = {loop.x_.data(), loop.t_prev_, h[l], loop.in_.u_act, &loop.road_, &loop.model_.constants(),
                      &loop.mode_};
        } else {
          scratch_x_[l] = loop.x_;
          slots[l] = {scratch_x_[l].data(), loop.t_prev_, h[src], loop.in_.u_act, &loop.road_,
                      &loop.model_.constants(), &scratch_mode_[l]};
        }
      }
      kernel_(slots.data(), n[first]);
      for (int l = 0; l < kLanes; ++l) {
        if (owner[l] < 0) continue;
        PlantLoop& loop = runs[l]->loop();
        loop.fixed_steps_ += n[l];
        loop.in_ = inputs_at(loop.road_, t1[l], loop.in_.u_act);
        pending[l] = false;
      }
    }
  }

  LaneKernel kernel_;
  std::array<State, kLanes> scratch_x_;
  std::array<Mode, kLanes> scratch_mode_;
};

std::vector<SimRecord> simulate_batch(const Params& p, const std::vector<BatchCase>& cases,
                                      const std::vector<Road>& roads,
                                      const std::vector<std::shared_ptr<Controller>>& controllers, double t_end,
                                      const LoopOptions& opt, int threads, int record_every, double settle,
                                      const std::function<bool(long, long)>& progress, int lanes, LaneIsa isa) {
  if (lanes != 1 && lanes != kLanes)
    throw std::invalid_argument("lanes = " + std::to_string(lanes) + " must be 1 or " + std::to_string(kLanes));
  for (size_t i = 0; i < cases.size(); ++i) {
    const BatchCase& c = cases[i];
    if (c.road < 0 || c.road >= static_cast<int>(roads.size()))
      throw std::invalid_argument("case " + std::to_string(i) + ": road index " + std::to_string(c.road) + " out of range");
    if (c.controller >= static_cast<int>(controllers.size()))
      throw std::invalid_argument("case " + std::to_string(i) + ": controller index out of range");
  }
  const bool in_lanes = lanes > 1 && opt.solver == Solver::Fixed;
  const LaneKernel kernel = in_lanes ? lane_kernel(isa) : nullptr;
  const long total = static_cast<long>(cases.size());
  std::vector<SimRecord> out(cases.size());
  std::vector<std::string> errors(cases.size());
  std::atomic<long> next{0}, done{0};
  std::atomic<bool> cancelled{false};
  std::mutex mu;
  std::condition_variable cv;

  auto finished = [&]() {
    {
      std::lock_guard<std::mutex> lock(mu);
      ++done;
    }
    cv.notify_one();
  };
  auto controller_of = [&](const BatchCase& c) {
    return c.controller >= 0 ? controllers[static_cast<size_t>(c.controller)].get() : nullptr;
  };
  auto worker = [&]() {
    for (long i = next++; i < total && !cancelled; i = next++) {
      const BatchCase& c = cases[static_cast<size_t>(i)];
      try {
        out[static_cast<size_t>(i)] = simulate(p, c.m_C, roads[static_cast<size_t>(c.road)], controller_of(c), t_end, opt,
                                               record_every, settle);
      } catch (const std::exception& e) {
        errors[static_cast<size_t>(i)] = e.what();
      }
      finished();
    }
  };
  auto lane_worker = [&]() {
    LaneGroup group(kernel);
    std::array<std::optional<Run>, kLanes> run;
    std::array<Run*, kLanes> live{};
    std::array<long, kLanes> index{};
    for (;;) {
      bool any_live = false;
      for (int l = 0; l < kLanes; ++l) {  // an empty lane takes the next case
        while (!live[l] && !cancelled) {
          const long i = next++;
          if (i >= total) break;
          const BatchCase& c = cases[static_cast<size_t>(i)];
          try {
            run[l].emplace(p, c.m_C, roads[static_cast<size_t>(c.road)], controller_of(c), t_end, opt, record_every, settle);
            live[l] = &*run[l];
            index[l] = i;
          } catch (const std::exception& e) {
            errors[static_cast<size_t>(i)] = e.what();
            finished();
          }
        }
        any_live |= live[l] != nullptr;
      }
      if (!any_live || cancelled) return;
      group.tick(live, [&](int l, const std::exception& e) {
        errors[static_cast<size_t>(index[l])] = e.what();
        run[l].reset();
        finished();
      });
      for (int l = 0; l < kLanes; ++l) {
        if (!live[l] || !live[l]->done()) continue;
        out[static_cast<size_t>(index[l])] = live[l]->finish();
        live[l] = nullptr;
        run[l].reset();
        finished();
      }
    }
  };
  const long per_thread = in_lanes ? kLanes : 1;
  const int n = std::max(1, std::min<int>(threads, static_cast<int>((total + per_thread - 1) / per_thread)));
  std::vector<std::thread> pool;
  for (int t = 0; t < n; ++t) {
    if (in_lanes) pool.emplace_back(lane_worker);
    else pool.emplace_back(worker);
  }
  // The caller's thread reports progress and may cancel (e.g. on Ctrl-C).
  for (long seen = 0; seen < total && !cancelled;) {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait_for(lock, std::chrono::milliseconds(200), [&] { return done.load() != seen; });
    seen = done.load();
    lock.unlock();
    if (progress && !progress(seen, total)) cancelled = true;
  }
  for (auto& th : pool) th.join();
  if (cancelled) throw std::runtime_error("batch cancelled after " + std::to_string(done.load()) + " of " +
                                          std::to_string(total) + " cases");
  for (size_t i = 0; i < errors.size(); ++i)
    if (!errors[i].empty()) throw std::invalid_argument("case " + std::to_string(i) + ": " + errors[i]);
  return out;
}

}  // namespace qcar

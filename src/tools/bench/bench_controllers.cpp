// Google Benchmark cases of the 200 Hz controllers (main() is in bench_main.cpp):
//
// BM_Intermediate: the intermediate controller (LinearMpc, horizon Nt from config), one
//   tick per iteration, replaying a recorded 200 Hz flight in order so the warm start
//   carries from tick to tick as in flight: from hover at the origin (yaw 0.4 rad), a step
//   reference to (1, -0.5, 1.5) m; the climb rides the soft vz bound for about a second,
//   then the vehicle settles. The flight restarts (reset()) when the recording ends.
// BM_LinearMpc: the same with the LMPC baseline's horizon N.
// BM_Pd: the cascaded PD baseline on the same states.
//
// Besides Google Benchmark's mean time per tick, each case reports the per-tick wall time
// percentiles (steady clock, around compute() only) as counters p50_us, p99_us, max_us,
// and the mean QP iterations.
#include "npe_control/core/linear_mpc.h"
#include "npe_control/core/model.h"
#include "npe_control/core/pd_controller.h"
#include "npe_control/core/settings.h"

#include <benchmark/benchmark.h>

#include <Eigen/StdVector>

#include <algorithm>
#include <chrono>
#include <vector>

namespace npe {
namespace {

using States = std::vector<Vector12, Eigen::aligned_allocator<Vector12>>;

const NpeSettings& benchSettings() {
  static const NpeSettings settings = loadSettings(defaultConfigPath());
  return settings;
}

constexpr double kYaw = 0.4;      // [rad]
constexpr double kTickS = 0.005;  // control period [s]
constexpr int kTicks = 800;       // 4 s of flight

const Eigen::VectorXd& flightReference() {
  static const Eigen::VectorXd refs = [] {
    const int n = benchSettings().model.horizon;
    Eigen::VectorXd r = Eigen::VectorXd::Zero(kNx * n);
    for (int k = 0; k < n; ++k) {
      r.segment<3>(kNx * k + kPx) << 1.0, -0.5, 1.5;
      r[kNx * k + kYaw] = kYaw;
    }
    return r;
  }();
  return refs;
}

// States of a closed-loop flight of the intermediate controller on the nonlinear model.
const States& recordedFlight() {
  static const States states = [] {
    const NpeSettings& s = benchSettings();
    LinearMpc mpc(s, s.intermediate.horizon);
    const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kTickS, 1, s.model.drag_nspm);
    States xs;
    Vector12 x = Vector12::Zero();
    x[kYaw] = kYaw;
    for (int t = 0; t < kTicks; ++t) {
      xs.push_back(x);
      Vector4 u;
      mpc.compute(x, flightReference(), u);
      x = plant.step(x, u);
    }
    return xs;
  }();
  return states;
}

// Per-tick wall times [us], preallocated so that recording never allocates in the loop.
class TickTimes {
 public:
  TickTimes() { us_.reserve(1 << 21); }
  void add(double us) {
    if (us_.size() < us_.capacity()) us_.push_back(us);
  }
  void report(benchmark::State& state) {
    if (us_.empty()) return;
    std::sort(us_.begin(), us_.end());
    auto pct = [this](double p) {
      return us_[std::min(us_.size() - 1, static_cast<std::size_t>(p * us_.size()))];
    };
    state.counters["p50_us"] = pct(0.50);
    state.counters["p99_us"] = pct(0.99);
    state.counters["max_us"] = us_.back();
  }

 private:
  std::vector<double> us_;
};

void runLinearMpc(benchmark::State& state, int horizon) {
  const States& xs = recordedFlight();
  LinearMpc mpc(benchSettings(), horizon);
  const Eigen::VectorXd& refs = flightReference();
  TickTimes times;
  std::size_t t = 0;
  long iterations = 0, ticks = 0, fallbacks = 0;
  Vector4 u;
  for (auto _ : state) {
    if (t == xs.size()) {
      t = 0;
      mpc.reset();
    }
    const auto start = std::chrono::steady_clock::now();
    mpc.compute(xs[t++], refs, u);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(u.data());
    times.add(std::chrono::duration<double, std::micro>(stop - start).count());
    iterations += mpc.info().iterations;
    fallbacks += mpc.info().fallback;
    ++ticks;
  }
  times.report(state);
  state.counters["qp_iterations"] = static_cast<double>(iterations) / std::max(1L, ticks);
  state.counters["fallbacks"] = static_cast<double>(fallbacks);
  state.counters["horizon"] = horizon;
}

void BM_Intermediate(benchmark::State& state) {
  runLinearMpc(state, benchSettings().intermediate.horizon);
}
BENCHMARK(BM_Intermediate)->Unit(benchmark::kMicrosecond);

void BM_LinearMpc(benchmark::State& state) { runLinearMpc(state, benchSettings().model.horizon); }
BENCHMARK(BM_LinearMpc)->Unit(benchmark::kMicrosecond);

void BM_Pd(benchmark::State& state) {
  const States& xs = recordedFlight();
  PdController pd(benchSettings());
  const Eigen::Vector3d p_ref(1.0, -0.5, 1.5), v_ref = Eigen::Vector3d::Zero();
  std::size_t t = 0;
  Vector4 u;
  for (auto _ : state) {
    if (t == xs.size()) t = 0;
    pd.compute(xs[t++], p_ref, v_ref, kYaw, u);
    benchmark::DoNotOptimize(u.data());
  }
}
BENCHMARK(BM_Pd);

}  // namespace
}  // namespace npe

// Google Benchmark case of the simulator (main() is in bench_main.cpp):
//
// BM_PlantStep: one 5 ms QuadrotorPlant::step (Simbody, the scenario's sim settings) per
//   iteration over the takeoff_land scenario, the vehicle moved up and down by a crude
//   altitude PD on the truth; the flight starts over when the scenario ends (untimed).
//   Counters: ticks_per_flight, internal_step_s (the integrator's last internal step).
//   Google Benchmark's time per iteration is the plant's wall time per 200 Hz tick.
#include "npe_control/core/settings.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include <benchmark/benchmark.h>

#include <cmath>
#include <string>

namespace npe {
namespace {

constexpr double kTickS = 0.005;  // control period [s]

void BM_PlantStep(benchmark::State& state) {
  const Scenario sc =
      loadScenario(std::string(NPE_SOURCE_DIR) + "/config/scenarios/takeoff_land.yaml");
  const VehicleParams v = loadSettings(defaultConfigPath()).vehicle;
  QuadrotorPlant plant(v, sc.sim, 0);
  plant.reset(sc.start_position_m, sc.start_yaw_rad);
  const int ticks = static_cast<int>(std::lround(sc.duration_s / kTickS));
  const double hover = v.mass_kg * 9.81;
  int k = 0;
  for (auto _ : state) {
    if (k == ticks || plant.failed()) {
      state.PauseTiming();
      plant.reset(sc.start_position_m, sc.start_yaw_rad);
      k = 0;
      state.ResumeTiming();
    }
    const QuadrotorPlant::State x = plant.state();
    const double z_ref = sc.reference.sample(k * kTickS).position_m.z();
    const double f = hover + v.mass_kg * (4.0 * (z_ref - x[2]) - 3.0 * x[5]);
    plant.step(Eigen::Vector4d(f, 0, 0, 0), kTickS);
    ++k;
  }
  if (plant.failed()) state.SkipWithError("the plant failed");
  state.counters["ticks_per_flight"] = ticks;
  state.counters["internal_step_s"] = plant.internalStep();
}
BENCHMARK(BM_PlantStep);

}  // namespace
}  // namespace npe

// The linear validity test's bound screening (TableElement::Screening) against the test as
// defined (test::referenceLinearTest), on the theta sequences of real closed-loop flights:
// NPE flies the first 12 s of every scenario in config/scenarios/ on the simulator, and at
// every tick every element of the table (in its LRU order) is checked both ways at that
// tick's state, references and disturbance estimate. Decision and reported row must agree
// on every check (the bar: 100 % on accepts, extra rejects < 1 %; screening is exact,
// so it must be 100 % on both).
#include "npe_control/core/disturbance_observer.h"
#include "npe_control/core/npe_scheduler.h"
#include "npe_control/core/validity.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include <gtest/gtest.h>

#include "../common/reference_checks.h"
#include "../common/test_util.h"

#include <dirent.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

namespace npe {
namespace {

std::vector<std::string> scenarioFiles() {
  const std::string dir = std::string(NPE_SOURCE_DIR) + "/config/scenarios";
  std::vector<std::string> files;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name.size() > 5 && name.substr(name.size() - 5) == ".yaml")
        files.push_back(dir + "/" + name);
    }
    closedir(d);
  }
  std::sort(files.begin(), files.end());
  return files;
}

TEST(ScreeningFlights, ScreenedLinearTestDecidesAsTheFullEvaluationInEveryScenario) {
  const NpeSettings settings = test::shipped();
  const std::vector<std::string> files = scenarioFiles();
  ASSERT_GE(files.size(), 7u);
  const double dt = 0.005;
  long checks = 0, accepts = 0, disagreements = 0, rows_total = 0, rows_evaluated = 0;
  for (const std::string& file : files) {
    SCOPED_TRACE(file);
    const Scenario scenario = loadScenario(file);
    SchedulerOptions opt;
    opt.mode = WorkerMode::kDeterministic;
    opt.control_dt_s = dt;
    opt.deliver_after_ticks = 2;
    NpeScheduler npe(settings, opt);
    const MpcProblem& problem = npe.problem();
    ValidityChecker checker(problem);
    DisturbanceObserver observer(settings);
    QuadrotorPlant plant(settings.vehicle, scenario.sim, 0);
    plant.resetToStart(scenario);
    const int N = problem.horizon();
    Eigen::VectorXd refs = Eigen::VectorXd::Zero(kNx * N);
    Vector4 u_applied = problem.uHover();
    const long ticks = std::lround(std::min(12.0, scenario.duration_s) / dt);
    for (long i = 0; i < ticks; ++i) {
      const double t = i * dt;
      const Vector12 odom = plant.odometry();
      observer.update(t, odom, u_applied);
      const Vector6 d = observer.estimate();
      sampleHorizon(scenario.reference, t, settings.model.dt_s, refs);
      for (const auto& e : npe.table().elements()) {
        checker.theta(*e, odom, refs, d);
        KktReport fast, full;
        const bool ok = checker.linearTest(*e, fast);
        const bool ref = test::referenceLinearTest(problem, *e, checker.lastTheta(), full);
        ++checks;
        if (ok != ref || fast.row != full.row) ++disagreements;
        if (ok) {
          ++accepts;
          rows_total += e->L.rows() + e->S.rows();
          rows_evaluated += checker.rowsEvaluated();
        }
      }
      const StepResult s = npe.step(odom, refs, t, d);
      plant.step(s.u, dt);
      u_applied = s.u;
      ASSERT_TRUE(plant.state().allFinite());
    }
  }
  std::printf(
      "%ld checks on flight thetas, %ld accepted, %ld disagreements; accepted checks "
      "evaluated %ld of %ld rows\n",
      checks, accepts, disagreements, rows_evaluated, rows_total);
  EXPECT_EQ(disagreements, 0);
  EXPECT_GT(checks, 10000);
  EXPECT_GT(accepts, 1000);
  EXPECT_LT(rows_evaluated, rows_total);  // the screening did skip rows
}

}  // namespace
}  // namespace npe

// The linear validity test as the table runs it (the float law with its deviation bounds,
// bound screening, the slack recursion) against the test as defined on the law in double
// precision (test::referenceLinearTest on the DenseLaw the builder computes), on the theta
// sequences of real closed-loop flights: NPE flies the first 12 s of every scenario in
// config/scenarios/ on the simulator, and at every tick every element of the table (in its
// LRU order) is checked both ways at that tick's state, references and disturbance
// estimate. The bar: 100 % agreement on accepts, extra rejects < 1 %. The nonlinear
// test of the float law is compared with the double law's on every check both accept.
#include "npe_control/core/controller_table.h"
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
#include <map>
#include <memory>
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

constexpr double kDt = 0.005;  // the control period [s]

// NPE flies the first `seconds` of `scenario` on the simulator (the deterministic worker,
// elements delivered two ticks after their job), with the disturbance observer's estimate.
// At every tick on_tick(odometry, references, estimate, tick) runs before the control step
// and after_step(its result, tick) after it; a fatal failure in either ends the flight.
template <class OnTick, class AfterStep>
void fly(const NpeSettings& settings, const Scenario& scenario, double seconds, NpeScheduler& npe,
         OnTick&& on_tick, AfterStep&& after_step) {
  const MpcProblem& problem = npe.problem();
  DisturbanceObserver observer(settings);
  QuadrotorPlant plant(settings.vehicle, scenario.sim, 0);
  plant.resetToStart(scenario);
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(kNx * problem.horizon());
  Vector4 u_applied = problem.uHover();
  const long ticks = std::lround(std::min(seconds, scenario.duration_s) / kDt);
  for (long i = 0; i < ticks; ++i) {
    const double t = i * kDt;
    const Vector12 odom = plant.odometry();
    observer.update(t, odom, u_applied);
    const Vector6 d = observer.estimate();
    sampleHorizon(scenario.reference, t, settings.model.dt_s, refs);
    on_tick(odom, refs, d, i);
    if (::testing::Test::HasFatalFailure()) return;
    const StepResult s = npe.step(odom, refs, t, d);
    after_step(s, i);
    if (::testing::Test::HasFatalFailure()) return;
    plant.step(s.u, kDt);
    u_applied = s.u;
    ASSERT_TRUE(plant.state().allFinite());
  }
}

SchedulerOptions flightOptions() {
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.control_dt_s = kDt;
  opt.deliver_after_ticks = 2;
  return opt;
}

TEST(ScreeningFlights, ScreenedLinearTestDecidesAsTheFullEvaluationInEveryScenario) {
  const NpeSettings settings = test::shipped();
  const std::vector<std::string> files = scenarioFiles();
  ASSERT_GE(files.size(), 7u);
  test::Agreement linear;
  long rows_total = 0, rows_evaluated = 0, nonlinear_checks = 0, nonlinear_disagreements = 0;
  std::size_t element_bytes = 0, most_bytes = 0;
  long elements = 0;
  for (const std::string& file : files) {
    SCOPED_TRACE(file);
    const Scenario scenario = loadScenario(file);
    NpeScheduler npe(settings, flightOptions());
    const MpcProblem& problem = npe.problem();
    ValidityChecker checker(problem), reference_checker(problem);
    ElementBuilder builder(problem);
    std::map<std::uint32_t, std::unique_ptr<DenseLaw>> laws;  // by element id
    auto check_table = [&](const Vector12& odom, const Eigen::VectorXd& refs, const Vector6& d,
                           long) {
      for (const auto& e : npe.table().elements()) {
        auto& law = laws[e->id];
        if (!law) {
          law = std::make_unique<DenseLaw>();
          ASSERT_TRUE(test::rebuildDenseLaw(builder, *e, *law)) << "element " << e->id;
        }
        checker.theta(*e, odom, refs, d);
        KktReport fast, full;
        const bool ok = checker.linearTest(*e, fast);
        const bool ref = test::referenceLinearTest(problem, *law, e->U, checker.lastTheta(), full);
        linear.add(ok, fast, ref, full);
        if (ok) {
          rows_total +=
              e->L.rows() + std::count_if(law->inactive.begin(), law->inactive.end(),
                                          [&](int r) { return r < problem.numStateRows(); });
          rows_evaluated += checker.rowsEvaluated();
        }
        if (ok && ref) {
          KktReport nl_fast, nl_full;
          const bool nl = checker.nonlinearTest(*e, odom, refs, d, nl_fast);
          const bool nl_ref = test::referenceNonlinearTest(
              problem, reference_checker, *law, e->U, checker.lastTheta(), odom, refs, d, nl_full);
          ++nonlinear_checks;
          nonlinear_disagreements += nl != nl_ref;
        }
      }
    };
    fly(settings, scenario, 12.0, npe, check_table, [](const StepResult&, long) {});
    if (HasFatalFailure()) return;
    for (const auto& e : npe.table().elements()) {
      element_bytes += e->bytes();
      most_bytes = std::max(most_bytes, e->bytes());
      ++elements;
    }
  }
  std::printf(
      "%ld checks on flight thetas, %ld accepted (reference: %ld), %ld accepts the reference "
      "rejects, %ld extra rejects, %ld rejects at another row; accepted checks evaluated %ld "
      "of %ld rows; nonlinear test: %ld checks, %ld disagreements\n",
      linear.checks, linear.accepts, linear.reference_accepts, linear.accept_disagreements,
      linear.extra_rejects, linear.row_differences, rows_evaluated, rows_total, nonlinear_checks,
      nonlinear_disagreements);
  std::printf("table elements at the flights' ends: %ld, %.0f bytes each on average, at most %zu\n",
              elements, static_cast<double>(element_bytes) / elements, most_bytes);
  // Issue 11's element size target, 24 kB (23,912 bytes the largest, 10 active state rows).
  EXPECT_LE(most_bytes, 24000u);
  EXPECT_EQ(linear.accept_disagreements, 0);
  EXPECT_LT(linear.extra_rejects, linear.reference_accepts / 100 + 1);
  EXPECT_GT(linear.checks, 10000);
  EXPECT_GT(linear.accepts, 1000);
  EXPECT_LT(rows_evaluated, rows_total);  // the screening did skip rows
  EXPECT_LT(nonlinear_disagreements, nonlinear_checks / 100 + 1);
}

// ControllerTable::query() with its rejection bounds, retests and successor links against the
// full scan (every element's linear and nonlinear test, unscreened, in LRU order), on the query
// points of real flights: NPE flies every scenario (20 s), then its final table is queried at
// every recorded tick's point. Both must find an element on the same ticks; the query serves
// the full scan's element, or, where a successor link served, one the unscreened tests pass.
TEST(ScreeningFlights, TableQueryServesWhatTheFullScanServesInEveryScenario) {
  const NpeSettings settings = test::shipped();
  const std::vector<std::string> files = scenarioFiles();
  ASSERT_GE(files.size(), 7u);
  long queries = 0, hits = 0, skipped = 0, retested = 0, examined = 0, successors = 0;
  for (const std::string& file : files) {
    SCOPED_TRACE(file);
    const Scenario scenario = loadScenario(file);
    NpeScheduler npe(settings, flightOptions());
    const MpcProblem& problem = npe.problem();
    struct Point {
      Vector12 x0;
      Eigen::VectorXd refs;
      Vector6 d;
    };
    std::vector<Point> points;
    long examined_before = 0;
    auto record = [&](const Vector12& odom, const Eigen::VectorXd& refs, const Vector6& d, long) {
      points.push_back({odom, refs, d});
      examined_before = npe.counters().examined;
    };
    // A miss looked at every element (each skipped, retested or checked).
    auto count_misses = [&](const StepResult& s, long i) {
      if (s.controller_id == 0) {
        ASSERT_EQ(npe.counters().examined - examined_before, s.table_size) << "tick " << i;
      }
    };
    fly(settings, scenario, 20.0, npe, record, count_misses);
    if (HasFatalFailure()) return;
    ControllerTable table(problem, settings.table.max_size);
    const auto& learnt = npe.table().elements();
    for (auto it = learnt.rbegin(); it != learnt.rend(); ++it)
      table.insert(std::make_unique<TableElement>(**it), 0.0);
    ValidityChecker reference(problem);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Point& p = points[i];
      std::uint32_t expected = 0;
      for (const auto& e : table.elements()) {
        e->screen.anchored = false;  // every row evaluated
        KktReport r;
        if (reference.check(*e, p.x0, p.refs, p.d, r)) {
          expected = e->id;
          break;
        }
      }
      const QueryResult q = table.query(p.x0, p.refs, p.d, static_cast<double>(i) * kDt);
      ASSERT_EQ(q.found, expected != 0u) << "tick " << i;
      if (q.successor) {
        ++successors;
        const auto it = std::find_if(table.elements().begin(), table.elements().end(),
                                     [&](const auto& e) { return e->id == q.id; });
        ASSERT_NE(it, table.elements().end());
        (*it)->screen.anchored = false;
        KktReport r;
        ASSERT_TRUE(reference.check(**it, p.x0, p.refs, p.d, r)) << "tick " << i;
      } else {
        ASSERT_EQ(q.found ? q.id : 0u, expected) << "tick " << i;
      }
      ++queries;
      hits += q.found;
      skipped += q.skipped;
      retested += q.retested;
      examined += q.examined();
    }
  }
  std::printf(
      "%ld queries on flight points, %ld served (%ld by a successor link); %ld element visits, "
      "%ld passed over by their rejection bound, %ld rejected again by one quantity\n",
      queries, hits, successors, examined, skipped, retested);
  EXPECT_GT(queries, 20000);
  EXPECT_GT(hits, queries / 2);
  EXPECT_GT(queries - hits, 0);  // and misses
  EXPECT_GT(skipped, 0);
  EXPECT_GT(retested, 0);
  EXPECT_GT(successors, 0);
}

}  // namespace
}  // namespace npe

// NPE scheduler (Alg. 1 + 2): closed loop on the nonlinear model, table reuse from a file,
// the worker thread's hand-over (never blocking the 200 Hz side), faults, allocations.
#include "npe_control/core/npe_scheduler.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <chrono>
#include <cstdio>
#include <stdexcept>
#include <thread>

// After the system headers: it redeclares malloc and friends.
#include "../common/alloc_counter.h"

namespace npe {
namespace {

using test::kConfig;
constexpr double kDt = 0.005;  // 200 Hz

// The worker in step with the ticks: each element arrives `ticks` after its job is posted.
SchedulerOptions deterministic(int ticks) {
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.control_dt_s = kDt;
  opt.deliver_after_ticks = ticks;
  return opt;
}

struct FlightStats {
  double rms_z = 0.0, max_vz = 0.0, z_at_top = 0.0, z_at_bottom = 0.0;
  long intermediate_ticks = 0;
};

// Takeoff/land cycles 0 -> 1.5 -> 0 m (6 s each) on the nonlinear model at 200 Hz, with
// the ground as a floor.
FlightStats fly(NpeScheduler& sched, int cycles) {
  const NpeSettings& ps = sched.problem().settings();
  const QuadrotorModel plant(ps.vehicle, 9.81, kDt, 1, ps.model.drag_nspm);
  Vector12 x = Vector12::Zero();
  FlightStats f;
  const long ticks = static_cast<long>(cycles * 12.0 / kDt);
  double err2 = 0.0;
  for (long i = 0; i < ticks; ++i) {
    const double t = i * kDt;
    const double z_ref = std::fmod(t, 12.0) < 6.0 ? 1.5 : 0.0;
    const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, z_ref}, 0.0);
    const StepResult r = sched.step(x, refs, t);
    if (r.controller_id == 0) ++f.intermediate_ticks;
    x = plant.step(x, r.u);
    if (x[kPz] < 0.0) {
      x[kPz] = 0.0;
      x[kVz] = std::max(0.0, x[kVz]);
    }
    err2 += (x[kPz] - z_ref) * (x[kPz] - z_ref);
    f.max_vz = std::max(f.max_vz, std::fabs(x[kVz]));
    if (std::fabs(std::fmod(t, 12.0) - 5.9) < 1e-9) f.z_at_top = x[kPz];
    if (std::fabs(std::fmod(t, 12.0) - 11.9) < 1e-9) f.z_at_bottom = x[kPz];
  }
  f.rms_z = std::sqrt(err2 / ticks);
  return f;
}

TEST(Scheduler, TakeoffLandLearnsATableAndReusesItFromAFile) {
  const NpeSettings s = loadSettings(kConfig);
  SchedulerOptions opt = deterministic(1);
  const std::string path = ::testing::TempDir() + "npe_sched_table.bin";
  long first_cycle_elements = 0;
  {
    NpeScheduler sched(s, opt);
    const FlightStats one = fly(sched, 1);
    first_cycle_elements = sched.counters().elements_added;
    const FlightStats more = fly(sched, 2);  // same table, two more cycles (restarts at t=0)
    const SchedulerCounters& c = sched.counters();
    std::printf("NLP solves %ld, elements %ld (first cycle %ld), intermediate %ld of %ld ticks\n",
                c.nlp_solves, c.elements_added, first_cycle_elements, c.intermediate_ticks,
                c.ticks);
    EXPECT_GT(first_cycle_elements, 5);
    EXPECT_LE(c.nlp_solves, 80);  // against 7200 for NMPC at every tick
    EXPECT_EQ(c.nlp_failures, 0) << c.last_failure;
    EXPECT_LT(static_cast<double>(c.intermediate_ticks) / c.ticks, 0.05);
    // Later cycles need (almost) nothing new.
    EXPECT_LE(c.elements_added - first_cycle_elements, 5);
    // Flight quality: reaches and holds 1.5 m, lands, respects |vz| <= 1 (model = plant).
    for (const FlightStats& f : {one, more}) {
      EXPECT_NEAR(f.z_at_top, 1.5, 0.02);
      EXPECT_NEAR(f.z_at_bottom, 0.0, 0.02);
      EXPECT_LE(f.max_vz, 1.0 + 1e-3);
    }
    std::string error;
    ASSERT_TRUE(sched.saveTable(path, &error)) << error;
  }
  // Fig. 5 of the paper: started from the saved table, the intermediate controller is not
  // needed.
  NpeScheduler again(s, opt);
  std::string error;
  ASSERT_TRUE(again.loadTable(path, &error)) << error;
  EXPECT_GT(again.table().size(), 0);
  const FlightStats f = fly(again, 1);
  EXPECT_EQ(f.intermediate_ticks, 0);
  EXPECT_EQ(again.counters().nlp_solves, 0);
  EXPECT_NEAR(f.z_at_top, 1.5, 0.02);
  std::remove(path.c_str());
}

// Deterministic mode with a delay per job (npe_replay's recorded latencies): each element
// arrives exactly its own number of ticks after its job was posted.
TEST(Scheduler, DeterministicDelaysPerJob) {
  const NpeSettings s = loadSettings(kConfig);
  SchedulerOptions opt = deterministic(1);  // overridden by the hook
  const std::vector<int> delays = {3, 1, 5, 2, 4};
  std::size_t asked = 0;
  opt.deliver_after_ticks_for_job = [&] { return delays[asked++ % delays.size()]; };
  NpeScheduler sched(s, opt);
  const QuadrotorModel plant(s.vehicle, 9.81, kDt, 1, s.model.drag_nspm);
  Vector12 x = Vector12::Zero();
  std::vector<long> seen;  // ticks from each job's post to its delivery
  long posted_at = -1;
  for (long i = 0; i < 1200 && seen.size() < delays.size(); ++i) {
    const Eigen::VectorXd refs = sched.problem().constantReference({0.3 * (i / 200), 0, 1.0}, 0.0);
    const StepResult r = sched.step(x, refs, i * kDt);
    if (r.job_finished) seen.push_back(i - posted_at);
    if (r.job_posted) posted_at = i;
    x = plant.step(x, r.u);
    x[kPz] = std::max(0.0, x[kPz]);
  }
  ASSERT_EQ(seen.size(), delays.size());
  for (std::size_t j = 0; j < delays.size(); ++j) EXPECT_EQ(seen[j], delays[j]) << "job " << j;
}

TEST(Scheduler, SlowWorkerNeverBlocksTheControlStep) {
  const NpeSettings s = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kThreaded;
  opt.control_dt_s = kDt;
  std::atomic<int> jobs_started{0};
  opt.before_job = [&] {
    ++jobs_started;
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  };
  NpeScheduler sched(s, opt);
  Vector12 x = Vector12::Zero();
  x[kPz] = 1.0;
  const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1.0}, 0.0);
  double worst_ms = 0.0;
  long ticks_until_element = -1;
  StepResult r;
  auto next = std::chrono::steady_clock::now();
  for (long i = 0; i < 200 && ticks_until_element < 0; ++i) {  // up to 1 s
    next += std::chrono::microseconds(5000);
    const auto t0 = std::chrono::steady_clock::now();
    r = sched.step(x, refs, i * kDt);
    worst_ms = std::max(
        worst_ms,
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (r.element_added) ticks_until_element = i;
    // While the job runs, no second job starts.
    if (i > 0 && ticks_until_element < 0) {
      EXPECT_LE(jobs_started.load(), 1);
    }
    std::this_thread::sleep_until(next);
  }
  // A blocking step would take >= 300 ms (the worker's sleep); measured worst case here is
  // well under a millisecond, the bound leaves room for a loaded machine.
  EXPECT_LT(worst_ms, 100.0);
  ASSERT_GE(ticks_until_element, 55);  // 300 ms / 5 ms = 60 ticks, minus slack
  EXPECT_EQ(sched.counters().jobs, 1);
  // The element made at this very state is used in the tick it arrived in.
  EXPECT_EQ(r.controller_id, sched.table().elements()[0]->id);
  EXPECT_NE(r.controller_id, 0u);
  std::printf("worst step %.3f ms while the worker slept 300 ms\n", worst_ms);
}

TEST(Scheduler, WorkerExceptionIsReportedAndTheNextJobRuns) {
  const NpeSettings s = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kThreaded;
  opt.control_dt_s = kDt;
  opt.retry_after_s = 0.0;
  std::atomic<int> calls{0};
  opt.before_job = [&] {
    if (calls++ == 0) throw std::runtime_error("injected fault");
  };
  NpeScheduler sched(s, opt);
  Vector12 x = Vector12::Zero();
  x[kPz] = 1.0;
  const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1.0}, 0.0);
  bool saw_failure = false;
  for (int i = 0; i < 400 && sched.table().size() == 0; ++i) {
    const StepResult r = sched.step(x, refs, i * kDt);
    EXPECT_TRUE(r.u.allFinite());
    if (sched.counters().nlp_failures > 0 && !saw_failure) {
      saw_failure = true;
      EXPECT_NE(std::string(sched.counters().last_failure).find("injected fault"),
                std::string::npos);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_TRUE(saw_failure);
  EXPECT_EQ(sched.table().size(), 1);
  EXPECT_GE(calls.load(), 2);
}

TEST(Scheduler, EveryInjectedFaultIsReportedAndTheWorkerRecovers) {
  const NpeSettings s = loadSettings(kConfig);
  const struct {
    WorkerFault fault;
    const char* reason;  // expected in the failure message
    bool nlp_ok;         // the NLP itself succeeded (the element failed)
  } drills[] = {
      {WorkerFault::kNlpFailure, "nlp failed", false},
      {WorkerFault::kNlpTimeout, "", false},  // time limit: NLP or element rejected
      {WorkerFault::kNlpNaN, "nlp failed", false},
      {WorkerFault::kQpInfeasible, "local QP infeasible", true},
      {WorkerFault::kQpMaxIterations, "local QP max_iterations", true},
      {WorkerFault::kException, "injected worker exception", false},
  };
  for (const auto& d : drills) {
    SCOPED_TRACE(toString(d.fault));
    SchedulerOptions opt = deterministic(1);
    opt.retry_after_s = 0.0;
    int jobs = 0;
    opt.fault_for_job = [&] { return jobs++ == 0 ? d.fault : WorkerFault::kNone; };
    NpeScheduler sched(s, opt);
    // On the ground, reference 1.5 m: hover inputs are far from the optimum, and the local
    // QP has several active rows (full thrust, then |vz| <= 1).
    const Vector12 x = Vector12::Zero();
    const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1.5}, 0.0);
    for (int i = 0; i < 10; ++i) {
      const StepResult r = sched.step(x, refs, i * kDt);
      ASSERT_TRUE(r.u.allFinite());
      EXPECT_TRUE((r.u.array() >= sched.problem().uMin().array() - 1e-12).all());
      EXPECT_TRUE((r.u.array() <= sched.problem().uMax().array() + 1e-12).all());
    }
    const SchedulerCounters& c = sched.counters();
    EXPECT_EQ(c.nlp_failures + c.build_failures, 1) << c.last_failure;
    if (d.nlp_ok) {
      EXPECT_EQ(c.build_failures, 1);
    }
    EXPECT_NE(std::string(c.last_failure), "");
    EXPECT_NE(std::string(c.last_failure).find(d.reason), std::string::npos) << c.last_failure;
    std::printf("%-18s -> %s\n", toString(d.fault), c.last_failure);
    EXPECT_EQ(sched.table().size(), 1) << "the next job must succeed";
    EXPECT_GE(jobs, 2);
  }
}

// table.backfill_misses: a tick the table missed while the worker was busy, and which the
// element that arrived next does not cover, is solved as soon as the worker is idle and
// the table serves the tick; its element is exact there (both validity tests pass).
TEST(Scheduler, ATickMissedWhileTheWorkerWasBusyIsLearntWhenItIsIdle) {
  for (bool backfill : {false, true}) {
    NpeSettings s = loadSettings(kConfig);
    s.table.backfill_misses = backfill;
    SchedulerOptions opt = deterministic(2);
    NpeScheduler sched(s, opt);
    const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1}, 0.0);
    const Vector12 x_a = test::hoverState({0, 0, 1}, 0.0);
    Vector12 x_b = test::hoverState({0.6, -0.4, 1.3}, 0.2);  // far from x_a
    x_b[kVx] = 0.8;
    const StepResult r0 = sched.step(x_a, refs, 0.0);  // empty table: job at x_a
    ASSERT_TRUE(r0.job_posted);
    const StepResult r1 = sched.step(x_b, refs, kDt);  // missed while busy
    ASSERT_EQ(r1.controller_id, 0u);
    ASSERT_FALSE(r1.job_posted);
    const StepResult r2 = sched.step(x_a, refs, 2 * kDt);  // x_a's element arrives and serves
    ASSERT_TRUE(r2.element_added) << sched.counters().last_failure;
    ASSERT_NE(r2.controller_id, 0u);
    ValidityChecker checker(sched.problem());
    KktReport report;
    ASSERT_FALSE(checker.check(*sched.table().elements().front(), x_b, refs, Vector6::Zero(),
                               report));  // it does not cover x_b
    EXPECT_EQ(r2.job_posted, backfill);
    EXPECT_EQ(sched.counters().backfills, backfill ? 1 : 0);
    sched.step(x_a, refs, 3 * kDt);
    const StepResult r4 = sched.step(x_a, refs, 4 * kDt);
    EXPECT_EQ(r4.element_added, backfill);
    EXPECT_EQ(sched.table().size(), backfill ? 2 : 1);
    if (backfill) {  // the table serves x_a with its element and holds x_b's
      const TableElement& e = *sched.table().elements().back();
      EXPECT_EQ(e.x0, x_b);
      EXPECT_TRUE(checker.check(e, x_b, refs, Vector6::Zero(), report)) << toString(report.result);
    }
  }
}

// table.neighbour_regions: a miss next to the newest element, in another critical region of
// that element's local QP (the reference moved below the hover: vz rows become active), is
// learnt from the local QP without an NLP when that region's law passes both validity tests
// there (decided again by an independent ValidityChecker); off, the NLP is solved.
TEST(Scheduler, AMissInANeighbouringRegionIsLearntWithoutAnNlp) {
  for (bool regions : {false, true}) {
    SCOPED_TRACE(regions ? "neighbour_regions on" : "neighbour_regions off");
    NpeSettings s = loadSettings(kConfig);
    s.table.neighbour_regions = regions;
    NpeScheduler sched(s, deterministic(1));
    const Vector12 x = test::hoverState({0, 0, 1.5}, 0.0);
    const Eigen::VectorXd hold = sched.problem().constantReference({0, 0, 1.5}, 0.0);
    double t = 0.0;
    ASSERT_TRUE(sched.step(x, hold, t).job_posted);
    ASSERT_TRUE(sched.step(x, hold, t += kDt).element_added) << sched.counters().last_failure;
    ASSERT_EQ(sched.counters().nlp_solves, 1);
    // The first reference below the hover that the element does not serve.
    ValidityChecker checker(sched.problem());
    KktReport report;
    Eigen::VectorXd down;
    for (double dz = 0.05; dz <= 1.5; dz += 0.05) {
      down = sched.problem().constantReference({0, 0, 1.5 - dz}, 0.0);
      if (!checker.check(*sched.table().elements().front(), x, down, Vector6::Zero(), report))
        break;
    }
    ASSERT_EQ(report.result, CheckResult::kNegativeSlack);
    const StepResult miss = sched.step(x, down, t += kDt);
    ASSERT_EQ(miss.controller_id, 0u);
    ASSERT_TRUE(miss.job_posted);
    const StepResult next = sched.step(x, down, t += kDt);
    ASSERT_TRUE(next.element_added) << sched.counters().last_failure;
    EXPECT_NE(next.controller_id, 0u);
    EXPECT_EQ(sched.counters().nlp_solves, regions ? 1 : 2);
    EXPECT_EQ(sched.counters().region_elements, regions ? 1 : 0);
    EXPECT_EQ(sched.counters().region_attempts, regions ? 1 : 0);  // the first job: empty table
    const TableElement& learnt = *sched.table().elements().front();
    EXPECT_TRUE(checker.check(learnt, x, down, Vector6::Zero(), report)) << toString(report.result);
    // A region's law keeps its parent's nominal point; an NLP's element is made at the miss.
    const TableElement& parent = *sched.table().elements().back();
    EXPECT_EQ(learnt.refs == parent.refs, regions);
  }
}

// Hold refinement: during a hold, an element that serves with a stationarity ratio above
// validity.refine_eps sends the idle worker to solve the NLP there, but only once the vehicle
// has settled (|v| <= refine_max_speed_mps, |omega| <= refine_max_rate_radps). Whether the
// element serves inexactly is decided by an independent ValidityChecker.
TEST(Scheduler, AHoldIsRefinedOnlyOnceTheVehicleHasSettled) {
  const NpeSettings base = loadSettings(kConfig);
  ASSERT_GT(base.validity.refine_eps, 0.0);
  // A point the table serves only inexactly (some element valid there, none with a ratio
  // <= refine_eps): found on a line of states.
  auto inexactPoint = [&](const NpeScheduler& sched, const Eigen::VectorXd& refs, double vx) {
    ValidityChecker checker(sched.problem());
    KktReport report;
    for (int i = 1; i <= 40; ++i) {
      Vector12 x = test::hoverState({0.01 * i, 0.005 * i, 1.0}, 0.0);
      x[kVx] = vx;
      bool valid = false, exact = false;
      for (const auto& e : sched.table().elements()) {
        if (!checker.check(*e, x, refs, Vector6::Zero(), report)) continue;
        valid = true;
        exact = exact || report.stationarity <= base.validity.refine_eps;
      }
      if (valid && !exact) return std::make_pair(true, x);
    }
    return std::make_pair(false, Vector12(Vector12::Zero()));
  };
  for (double speed_max : {base.validity.refine_max_speed_mps, 10.0}) {
    NpeSettings s = base;
    s.validity.refine_max_speed_mps = speed_max;
    SchedulerOptions opt = deterministic(1);
    NpeScheduler sched(s, opt);
    const Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1}, 0.0);
    const Vector12 x_a = test::hoverState({0, 0, 1}, 0.0);
    double t = 0.0;
    ASSERT_TRUE(sched.step(x_a, refs, t).job_posted);
    ASSERT_TRUE(sched.step(x_a, refs, t += kDt).element_added) << sched.counters().last_failure;
    ASSERT_EQ(sched.counters().refinements, 0);  // exact at x_a

    // Moving (0.5 m/s) towards the setpoint: refined only when the speed gate allows it.
    const auto [moving_found, x_moving] = inexactPoint(sched, refs, -0.5);
    ASSERT_TRUE(moving_found);
    ASSERT_GT(x_moving.segment<3>(kVx).norm(), base.validity.refine_max_speed_mps);
    const StepResult r_moving = sched.step(x_moving, refs, t += kDt);
    ASSERT_NE(r_moving.controller_id, 0u);
    const bool gate_open = speed_max > 0.5;
    EXPECT_EQ(r_moving.job_posted, gate_open);
    EXPECT_EQ(sched.counters().refinements, gate_open ? 1 : 0);
    sched.step(x_a, refs, t += kDt);  // the refinement (if any) arrives

    // At rest at an inexact point: refined.
    const auto [rest_found, x_rest] = inexactPoint(sched, refs, 0.0);
    ASSERT_TRUE(rest_found);
    const StepResult r_rest = sched.step(x_rest, refs, t += kDt);
    ASSERT_NE(r_rest.controller_id, 0u);
    EXPECT_TRUE(r_rest.job_posted) << "speed gate " << speed_max;
    EXPECT_EQ(sched.counters().refinements, gate_open ? 2 : 1);
  }
}

// table.solve_ahead: the NLP of a job posted on a miss is solved at the state the model
// predicts for the element's arrival (the tick's command held over the worker's delivery
// time), and at the references of that time. Ground truth: a finer integration of the
// model, and a reference linear in time (the samples' interpolation is exact on it).
TEST(Scheduler, SolveAheadSolvesAtTheStateAndReferencesOfTheElementsArrival) {
  for (bool ahead : {false, true}) {
    NpeSettings s = loadSettings(kConfig);
    s.table.solve_ahead = ahead;
    SchedulerOptions opt = deterministic(2);
    NpeScheduler sched(s, opt);
    const MpcProblem& problem = sched.problem();
    const int N = problem.horizon();
    const double dt = problem.model().dt(), lead = 2 * kDt;
    // A ramp at 0.5 m/s along x from hover at 1 m, starting now (t = 0).
    auto rampRefs = [&](double t0) {
      Eigen::VectorXd r = Eigen::VectorXd::Zero(kNx * N);
      for (int k = 0; k < N; ++k) {
        r(kNx * k + kPx) = 0.5 * (t0 + (k + 1) * dt);
        r(kNx * k + kPz) = 1.0;
        r(kNx * k + kVx) = 0.5;
      }
      return r;
    };
    Vector12 x0 = test::hoverState({0, 0, 1}, 0.0);
    x0[kVx] = 0.2;
    const StepResult r = sched.step(x0, rampRefs(0.0), 0.0);
    ASSERT_TRUE(r.job_posted);
    ASSERT_EQ(r.controller_id, 0u);
    sched.step(x0, rampRefs(kDt), kDt);
    const StepResult delivered = sched.step(x0, rampRefs(2 * kDt), 2 * kDt);
    ASSERT_TRUE(delivered.element_added) << sched.counters().last_failure;
    const TableElement& e = *sched.table().elements().front();
    const QuadrotorModel fine(s.vehicle, s.model.gravity_mps2, lead, 100, s.model.drag_nspm);
    const Vector12 x_expected = ahead ? fine.step(x0, r.u) : x0;
    EXPECT_LE((e.x0 - x_expected).cwiseAbs().maxCoeff(), 1e-7) << "ahead " << ahead;
    if (ahead) {
      EXPECT_GT((e.x0 - x0).norm(), 1e-4);  // it did move
    }
    const Eigen::VectorXd refs_expected = rampRefs(ahead ? lead : 0.0);
    const int stride = static_cast<int>(e.refs.size()) / N;  // position first in each step
    for (int k = 0; k < N; ++k)
      for (int j = 0; j < 3; ++j)
        EXPECT_NEAR(e.refs(stride * k + j), refs_expected(kNx * k + kPx + j), 1e-12)
            << "ahead " << ahead << " step " << k;
  }
}

TEST(Scheduler, ControlStepDoesNotAllocate) {
  const NpeSettings s = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kThreaded;
  opt.control_dt_s = kDt;
  NpeScheduler sched(s, opt);
  const QuadrotorModel plant(s.vehicle, 9.81, kDt, 1, s.model.drag_nspm);
  Vector12 x = Vector12::Zero();
  Eigen::VectorXd refs = sched.problem().constantReference({0, 0, 1.5}, 0.0);
  countThisThread();  // the worker's allocations (NLP, element) do not count
  g_allocations = 0;
  g_count_allocations = true;
  long table_ticks = 0, intermediate_ticks = 0, added = 0;
  for (int i = 0; i < 1200; ++i) {  // 6 s: intermediate ticks, hand-overs, table ticks
    const StepResult r = sched.step(x, refs, i * kDt);
    (r.controller_id == 0 ? intermediate_ticks : table_ticks)++;
    added += r.element_added;
    x = plant.step(x, r.u);
    x[kPz] = std::max(0.0, x[kPz]);
    if (i % 20 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(3));
  }
  g_count_allocations = false;
  EXPECT_GT(table_ticks, 0);
  EXPECT_GT(intermediate_ticks, 0);
  EXPECT_GT(added, 0);
  EXPECT_GT(sched.counters().local_ticks, 0);  // the local intermediate flew misses too
  EXPECT_EQ(g_allocations.load(), 0)
      << (NPE_COUNT_MALLOC ? "operator new + malloc counted" : "operator new counted");
}

}  // namespace
}  // namespace npe

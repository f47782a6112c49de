// The Controller interface and its factory: each controller through the interface gives
// exactly the command of its own class on the same inputs (the ground truth), reports
// what it did, and the real-time ones do not allocate in step().
#include "npe_control/core/controller.h"

#include "npe_control/core/linear_mpc.h"
#include "npe_control/core/nmpc_controller.h"
#include "npe_control/core/pd_controller.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <chrono>
#include <stdexcept>
#include <thread>

// After the system headers: it redeclares malloc and friends.
#include "../common/alloc_counter.h"

namespace npe {
namespace {

constexpr double kDt = 0.005;  // 200 Hz

SchedulerOptions deterministic() {
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.control_dt_s = kDt;
  opt.deliver_after_ticks = 2;
  return opt;
}

// A moving reference: r_k at 0.02 k s along a line at 1 m/s in x, climbing, yaw turning,
// so that every sample differs from the others.
Eigen::VectorXd movingReference(int N) {
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(kNx * N);
  for (int k = 0; k < N; ++k) {
    refs(kNx * k + kPx) = 0.2 + 0.02 * (k + 1);
    refs(kNx * k + kPz) = 1.0 + 0.01 * (k + 1);
    refs(kNx * k + kVx) = 1.0;
    refs(kNx * k + kVz) = 0.5;
    refs(kNx * k + kYaw) = 0.3 + 0.05 * (k + 1);
  }
  return refs;
}

Vector12 someState() {
  Vector12 x = test::hoverState({0.1, -0.2, 0.9}, 0.2);
  x[kVx] = 0.4;
  x[kRoll] = 0.05;
  x[kWz] = 0.1;
  return x;
}

Vector6 someDisturbance() {
  Vector6 d;
  d << 0.3, -0.2, 0.5, 0.01, -0.02, 0.005;
  return d;
}

TEST(Controller, TheFactoryKnowsTheFourNames) {
  const NpeSettings& s = test::shipped();
  for (const char* name : {"npe", "lmpc", "pd", "nmpc"}) {
    SCOPED_TRACE(name);
    EXPECT_TRUE(isControllerName(name));
    const std::unique_ptr<Controller> c = makeController(name, s, deterministic());
    ASSERT_TRUE(c);
    EXPECT_STREQ(c->name(), name);
    EXPECT_EQ(c->scheduler() != nullptr, std::string(name) == "npe");  // only NPE has a table
  }
  for (const char* name : {"mpc", "", "NPE", "pd "}) {
    EXPECT_FALSE(isControllerName(name));
    EXPECT_THROW(makeController(name, s, deterministic()), std::invalid_argument) << name;
  }
}

TEST(Controller, BaselinesGiveTheirOwnClassesCommands) {
  const NpeSettings& s = test::shipped();
  const int N = s.model.horizon;
  const Vector12 x = someState();
  const Eigen::VectorXd refs = movingReference(N);
  const Vector6 d = someDisturbance();

  ControlReport r;
  Vector4 u;
  LinearMpc lmpc(s, N);
  lmpc.compute(x, refs, u, d);
  makeController("lmpc", s, deterministic())->step(x, refs, 1.0, d, r);
  EXPECT_EQ(r.u, u);
  EXPECT_EQ(r.controller_id, kBaselineId);
  EXPECT_EQ(r.fallback, lmpc.info().fallback);
  EXPECT_GT(r.control_step_ms, 0.0);
  EXPECT_FALSE(r.nlp_solved);

  NmpcController nmpc(s);
  nmpc.compute(x, refs, u, d);
  makeController("nmpc", s, deterministic())->step(x, refs, 1.0, d, r);
  EXPECT_EQ(r.u, u);
  EXPECT_TRUE(r.nlp_solved);
  EXPECT_GT(r.nlp_ms, 0.0);
  EXPECT_GE(r.control_step_ms, r.nlp_ms);
  EXPECT_FALSE(r.job_posted || r.job_finished || r.element_added || r.nlp_running);
}

// The PD is given the same samples as the MPCs and tracks the first, r1 = r(t + dt).
TEST(Controller, PdTracksTheFirstReferenceSample) {
  const NpeSettings& s = test::shipped();
  const Vector12 x = someState();
  const Eigen::VectorXd refs = movingReference(s.model.horizon);
  const Vector6 d = someDisturbance();
  PdController pd(s);
  Vector4 u_r1, u_r2;
  pd.compute(x, refs.segment<3>(kPx), refs.segment<3>(kVx), refs(kYaw), u_r1, d);
  pd.compute(x, refs.segment<3>(kNx + kPx), refs.segment<3>(kNx + kVx), refs(kNx + kYaw), u_r2, d);
  ControlReport r;
  makeController("pd", s, deterministic())->step(x, refs, 1.0, d, r);
  EXPECT_EQ(r.u, u_r1);
  EXPECT_NE(r.u, u_r2);
  EXPECT_EQ(r.controller_id, kBaselineId);
}

// NPE through the interface: the scheduler's step, tick by tick, on a closed loop in which
// the table grows (same options, same inputs, two instances).
TEST(Controller, NpeReportsTheSchedulersSteps) {
  const NpeSettings& s = test::shipped();
  NpeScheduler direct(s, deterministic());
  const std::unique_ptr<Controller> npe = makeController("npe", s, deterministic());
  const QuadrotorModel plant(s.vehicle, 9.81, kDt, 1);
  const Eigen::VectorXd refs = direct.problem().constantReference({0, 0, 1.0}, 0.0);
  Vector12 x = Vector12::Zero();
  long added = 0, posted = 0, finished = 0;
  ControlReport r;
  for (int i = 0; i < 400; ++i) {
    const StepResult expected = direct.step(x, refs, i * kDt);
    npe->step(x, refs, i * kDt, Vector6::Zero(), r);
    ASSERT_EQ(r.u, expected.u) << i;
    ASSERT_EQ(r.controller_id, static_cast<int>(expected.controller_id)) << i;
    EXPECT_EQ(r.job_posted, expected.job_posted);
    EXPECT_EQ(r.job_finished, expected.job_finished);
    EXPECT_EQ(r.element_added, expected.element_added);
    EXPECT_EQ(r.nlp_running, expected.nlp_running);
    EXPECT_EQ(r.fallback, expected.fallback);
    EXPECT_EQ(r.intermediate_ms > 0.0, expected.intermediate_ms > 0.0);
    added += r.element_added;
    posted += r.job_posted;
    finished += r.job_finished;
    if (r.job_finished) {  // an NLP, or a neighbouring region's law of a local QP
      EXPECT_GT(r.job_nlp_ms + r.job_local_qp_ms, 0.0);
    }
    x = plant.step(x, r.u);
    x[kPz] = std::max(0.0, x[kPz]);
  }
  EXPECT_GT(added, 0);
  EXPECT_GE(posted, finished);
  EXPECT_EQ(npe->scheduler()->table().size(), direct.table().size());
  EXPECT_EQ(npe->scheduler()->counters().ticks, 400);
}

// The plan of the command in use (npe/predicted_path): the applied input first, then the
// controller's own plan; its rollout on the prediction model tracks the reference.
TEST(Controller, PlannedInputsAreTheCommandsPlan) {
  const NpeSettings& s = test::shipped();
  const int N = s.model.horizon;
  Eigen::VectorXd U = Eigen::VectorXd::Constant(kNu * N, -7.0), expected(kNu * N);
  for (const char* name : {"npe", "lmpc", "pd", "nmpc"})
    EXPECT_FALSE(makeController(name, s, deterministic())->plannedInputs(U)) << name;
  EXPECT_EQ(U(0), -7.0);  // untouched

  // The baselines: their own class's plan, the first input the one applied.
  const Vector12 x = someState();
  const Eigen::VectorXd refs = movingReference(N);
  ControlReport r;
  const std::unique_ptr<Controller> pd = makeController("pd", s, deterministic());
  pd->step(x, refs, 0.0, someDisturbance(), r);
  EXPECT_FALSE(pd->plannedInputs(U));  // plans nothing
  LinearMpc lmpc(s, N);
  Vector4 u;
  lmpc.compute(x, refs, u, someDisturbance());
  lmpc.plannedInputs(expected);
  const std::unique_ptr<Controller> l = makeController("lmpc", s, deterministic());
  l->step(x, refs, 0.0, someDisturbance(), r);
  ASSERT_TRUE(l->plannedInputs(U));
  EXPECT_EQ(U.head<kNu>(), r.u);
  EXPECT_EQ(U.tail(kNu * (N - 1)), expected.tail(kNu * (N - 1)));
  NmpcController nmpc(s);
  nmpc.compute(x, refs, u, someDisturbance());
  nmpc.plannedInputs(expected);
  const std::unique_ptr<Controller> n = makeController("nmpc", s, deterministic());
  n->step(x, refs, 0.0, someDisturbance(), r);
  ASSERT_TRUE(n->plannedInputs(U));
  EXPECT_EQ(U, expected);
  EXPECT_EQ(U.head<kNu>(), r.u);

  // NPE, taking off to 1 m: elements and the intermediate controller both plan; in the
  // hover the plan's rollout stays at the setpoint over the horizon.
  const std::unique_ptr<Controller> npe = makeController("npe", s, deterministic());
  const MpcProblem& problem = npe->scheduler()->problem();
  const QuadrotorModel plant(s.vehicle, 9.81, kDt, 1);
  const Eigen::VectorXd hold = problem.constantReference({0, 0, 1.0}, 0.0);
  Vector12 y = Vector12::Zero();
  int element_ticks = 0, intermediate_ticks = 0;
  double worst = 0.0;
  for (int i = 0; i < 1200; ++i) {
    npe->step(y, hold, i * kDt, Vector6::Zero(), r);
    ASSERT_TRUE(npe->plannedInputs(U)) << i;
    ASSERT_EQ(U.head<kNu>(), r.u) << i;
    ASSERT_TRUE(U.allFinite()) << i;
    (r.controller_id > 0 ? element_ticks : intermediate_ticks) += 1;
    if (i >= 1000) {  // hovering
      Vector12 z = y;
      for (int k = 0; k < N; ++k) {
        z = problem.model().step(z, U.segment<kNu>(kNu * k));
        worst = std::max(worst, (z.segment<3>(kPx) - Eigen::Vector3d(0, 0, 1.0)).norm());
      }
    }
    y = plant.step(y, r.u);
    y[kPz] = std::max(0.0, y[kPz]);
  }
  EXPECT_GT(element_ticks, 0);
  EXPECT_GT(intermediate_ticks, 0);
  EXPECT_LT(worst, 0.01) << "the hover's plan leaves the setpoint";
}

// The real-time controllers' step() through the interface allocates nothing (NPE with its
// worker thread, whose NLPs do allocate, on another thread).
TEST(Controller, RealTimeStepsDoNotAllocate) {
  const NpeSettings& s = test::shipped();
  SchedulerOptions threaded;
  threaded.mode = WorkerMode::kThreaded;
  threaded.control_dt_s = kDt;
  const QuadrotorModel plant(s.vehicle, 9.81, kDt, 1);
  countThisThread();
  for (const char* name : {"npe", "lmpc", "pd"}) {
    SCOPED_TRACE(name);
    const std::unique_ptr<Controller> c = makeController(name, s, threaded);
    const Eigen::VectorXd refs = movingReference(s.model.horizon);
    Vector12 x = Vector12::Zero();
    ControlReport r;
    c->step(x, refs, 0.0, Vector6::Zero(), r);  // first touch of every workspace
    long added = 0;
    g_allocations = 0;
    g_count_allocations = true;
    for (int i = 1; i < 1200; ++i) {
      c->step(x, refs, i * kDt, someDisturbance(), r);
      added += r.element_added;
      x = plant.step(x, r.u);
      x[kPz] = std::max(0.0, x[kPz]);
      if (i % 20 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(3));
    }
    g_count_allocations = false;
    EXPECT_EQ(g_allocations.load(), 0)
        << (NPE_COUNT_MALLOC ? "operator new + malloc counted" : "operator new counted");
    if (c->scheduler()) {
      EXPECT_GT(added, 0);  // hand-overs happened inside the counted ticks
    }
  }
}

}  // namespace
}  // namespace npe

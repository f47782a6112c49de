// The Supervisor: the mode from the odometry's age (thresholds worked out by hand on times
// that are exact in binary), the safe commands, the held pose before any reference, the
// observer in front of the controller, the counters, and no allocation per tick.
#include "npe_control/core/supervisor.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <cmath>
#include <limits>
#include <stdexcept>

// After the system headers: it redeclares malloc and friends.
#include "../common/alloc_counter.h"

namespace npe {
namespace {

constexpr double kTick = 1.0 / 256;  // exact in binary: ages are exact multiples of it

// Records what it was given and returns the report it is told to.
class FakeController final : public Controller {
 public:
  explicit FakeController(int horizon) : refs(Eigen::VectorXd::Zero(kNx * horizon)) {
    report.u << 5.0, 0.1, -0.2, 0.03;
  }
  const char* name() const override { return "fake"; }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& r, double t_s,
            const Vector6& d_in, ControlReport& out) override {
    ++calls;
    x = x0;
    refs = r;  // same size: no allocation
    t = t_s;
    d = d_in;
    out = report;
  }
  ControlReport report;
  int calls = 0;
  Vector12 x = Vector12::Zero();
  Eigen::VectorXd refs;
  double t = -1.0;
  Vector6 d = Vector6::Zero();
};

// A supervisor around a FakeController it keeps a pointer to.
struct Rig {
  explicit Rig(const SupervisorSettings& supervision = SupervisorSettings(),
               const NpeSettings& settings = test::shipped()) {
    auto c = std::make_unique<FakeController>(settings.model.horizon);
    fake = c.get();
    supervisor = std::make_unique<Supervisor>(std::move(c), settings, supervision);
  }
  FakeController* fake;
  std::unique_ptr<Supervisor> supervisor;
};

OdometryInput fresh(const Vector12& x, double t) {
  OdometryInput o;
  o.x = x;
  o.received_s = t;
  o.have_good = true;
  return o;
}

double hoverThrust() {
  const NpeSettings& s = test::shipped();
  return s.vehicle.mass_kg * s.model.gravity_mps2;
}

TEST(Supervisor, ModeFollowsTheOdometrysAgeAndTheNewestMessage) {
  SupervisorSettings s;  // timeout 0.1 s, hover hold 2 s
  OdometryInput o;
  double age = 0.0;
  EXPECT_EQ(decideMode(o, 5.0, s, &age), ControlMode::kNoOdometry);
  EXPECT_EQ(age, kNoOdometryAge);
  o = fresh(Vector12::Zero(), 1.0);
  EXPECT_EQ(decideMode(o, 1.0, s, &age), ControlMode::kControl);
  EXPECT_EQ(age, 0.0);
  EXPECT_EQ(decideMode(o, 1.0 + 0.0625, s), ControlMode::kControl);
  EXPECT_EQ(decideMode(o, 1.125, s, &age), ControlMode::kStaleHover);  // 0.125 > 0.1
  EXPECT_EQ(age, 0.125);
  EXPECT_EQ(decideMode(o, 3.0, s), ControlMode::kStaleHover);  // exactly hover_hold_time
  EXPECT_EQ(decideMode(o, 3.0 + kTick, s), ControlMode::kStaleZero);
  s.odometry_timeout_s = 0.125;  // the timeout itself is still fresh
  EXPECT_EQ(decideMode(o, 1.125, s), ControlMode::kControl);
  o.last_was_bad = true;  // the newest message was refused: not flown on, however recent
  EXPECT_EQ(decideMode(o, 1.0, s), ControlMode::kStaleHover);
  EXPECT_EQ(decideMode(o, 3.5, s), ControlMode::kStaleZero);
  s.hover_hold_time_s = 0.0;
  EXPECT_EQ(decideMode(o, 1.0 + kTick, s), ControlMode::kStaleZero);
}

// No odometry, then odometry at 256 Hz for 1 s, then none: the controller flies until the
// state is 26 ticks old (26 / 256 s > 0.1 s), hover thrust until 512 ticks (2 s), then zero
// thrust; odometry back: control again.
TEST(Supervisor, SafeCommandsWhenTheOdometryStops) {
  Rig rig;
  Supervisor& sup = *rig.supervisor;
  const Vector12 x = test::hoverState({1, 2, 3}, 0.5);
  OdometryInput odometry;
  long i = 0;
  for (; i < 128; ++i) {  // nothing yet
    const TickResult& r = sup.tick(i * kTick, 0.0, odometry, nullptr);
    ASSERT_EQ(r.mode, ControlMode::kNoOdometry);
    ASSERT_EQ(r.u, Vector4::Zero());
    ASSERT_EQ(r.control.controller_id, kBaselineId);
  }
  EXPECT_EQ(rig.fake->calls, 0);
  const long first = i;
  for (; i < first + 256; ++i) {
    odometry = fresh(x, i * kTick);
    const TickResult& r = sup.tick(i * kTick, 0.0, odometry, nullptr);
    ASSERT_EQ(r.mode, ControlMode::kControl);
    ASSERT_EQ(r.u.tail<3>(), rig.fake->report.u.tail<3>());
    ASSERT_DOUBLE_EQ(r.u(0), rig.fake->report.u(0) / r.thrust_effectiveness);
    ASSERT_EQ(rig.fake->t, i * kTick);
  }
  const long last = i - 1;  // the last state, received at last * kTick
  for (; i <= last + 600; ++i) {
    const TickResult& r = sup.tick(i * kTick, 0.0, odometry, nullptr);
    const long k = i - last;
    ASSERT_EQ(r.odometry_age_s, k * kTick);
    if (k <= 25) {
      ASSERT_EQ(r.mode, ControlMode::kControl) << k;
    } else if (k <= 512) {
      ASSERT_EQ(r.mode, ControlMode::kStaleHover) << k;
      ASSERT_NEAR(r.u(0), hoverThrust() / r.thrust_effectiveness, 1e-12);
      ASSERT_EQ(r.u.tail<3>(), Eigen::Vector3d::Zero());
    } else {
      ASSERT_EQ(r.mode, ControlMode::kStaleZero) << k;
      ASSERT_EQ(r.u, Vector4::Zero());
    }
  }
  EXPECT_EQ(rig.fake->calls, 256 + 25);
  odometry = fresh(x, i * kTick);
  EXPECT_EQ(sup.tick(i * kTick, 0.0, odometry, nullptr).mode, ControlMode::kControl);
  const SupervisorCounters& n = sup.counters();
  EXPECT_EQ(n.ticks, i + 1);
  EXPECT_EQ(n.safe_ticks, 128 + (600 - 25));
}

TEST(Supervisor, ARefusedMessageStopsTheControllerAtOnce) {
  Rig rig;
  OdometryInput odometry = fresh(Vector12::Zero(), 0.0);
  EXPECT_EQ(rig.supervisor->tick(0.0, 0.0, odometry, nullptr).mode, ControlMode::kControl);
  odometry.last_was_bad = true;
  const TickResult& r = rig.supervisor->tick(kTick, 0.0, odometry, nullptr);
  EXPECT_EQ(r.mode, ControlMode::kStaleHover);
  EXPECT_NEAR(r.u(0), hoverThrust() / r.thrust_effectiveness, 1e-12);
  EXPECT_EQ(rig.fake->calls, 1);
  odometry = fresh(Vector12::Zero(), 2 * kTick);  // a good one again
  EXPECT_EQ(rig.supervisor->tick(2 * kTick, 0.0, odometry, nullptr).mode, ControlMode::kControl);
}

// p(t) = (t, 0, 1), v = (1, 0, 0), yaw 0.25: known at every time.
class Line final : public ReferenceSource {
 public:
  ReferencePoint sample(double t) const override {
    ReferencePoint r;
    r.position_m = Eigen::Vector3d(t, 0, 1);
    r.velocity_mps = Eigen::Vector3d(1, 0, 0);
    r.yaw_rad = 0.25;
    return r;
  }
};

TEST(Supervisor, HoldsTheFirstValidPoseUntilAReferenceArrives) {
  Rig rig;
  Supervisor& sup = *rig.supervisor;
  const int N = sup.horizon();
  const double dt = sup.stepSeconds();
  EXPECT_EQ(N, test::shipped().model.horizon);
  EXPECT_EQ(dt, test::shipped().model.dt_s);
  sup.tick(0.0, 100.0, OdometryInput(), nullptr);
  EXPECT_EQ(sup.references(), Eigen::VectorXd::Zero(kNx * N));  // nothing to hold yet
  Vector12 x = test::hoverState({1, 2, 3}, 0.5);
  x[kVx] = 2.0;  // moving: the hold is still a pose at rest
  sup.tick(kTick, 100.0, fresh(x, kTick), nullptr);
  x[kPx] = 4.0;  // the vehicle moves on; the hold stays where it was first
  sup.tick(2 * kTick, 100.5, fresh(x, 2 * kTick), nullptr);
  for (int k = 0; k < N; ++k) {
    const auto r = rig.fake->refs.segment<kNx>(kNx * k);
    EXPECT_EQ(r.segment<3>(kPx), Eigen::Vector3d(1, 2, 3)) << k;
    EXPECT_EQ(r.segment<3>(kVx), Eigen::Vector3d::Zero());
    EXPECT_EQ(r(kYaw), 0.5);
  }
  // A reference: sampled on its own clock (100.5 s here), not the tick's.
  const Line line;
  sup.tick(3 * kTick, 100.5, fresh(x, 3 * kTick), &line);
  for (int k = 1; k <= N; ++k) {
    const auto r = rig.fake->refs.segment<kNx>(kNx * (k - 1));
    EXPECT_DOUBLE_EQ(r(kPx), 100.5 + k * dt) << k;
    EXPECT_EQ(r(kVx), 1.0);
    EXPECT_EQ(r(kYaw), 0.25);
  }
  EXPECT_EQ(sup.references(), rig.fake->refs);
}

// The observer is updated on control ticks only, with that tick's state and the command
// sent in the tick before, and its estimate is what the controller gets: a twin observer
// fed the same way by hand gives the same estimates, bit for bit.
TEST(Supervisor, TheObserverRunsInFrontOfTheControllerOnFreshStatesOnly) {
  const NpeSettings& s = test::shipped();
  Rig rig;
  rig.fake->report.u << hoverThrust(), 0.0, 0.0, 0.0;
  Supervisor& sup = *rig.supervisor;
  DisturbanceObserver twin(s);
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kTick, 1);
  Vector6 push;
  push << 0.8, -0.4, 1.0, 0.02, 0.0, -0.01;  // the plant's external wrench
  Vector12 x = test::hoverState({0, 0, 1}, 0.0);
  // The command sent at the tick of the last measurement the twin took: it acted from then on.
  Vector4 u_at_measurement = Vector4::Zero();
  OdometryInput odometry;
  for (long i = 0; i < 800; ++i) {
    const double t = i * kTick;
    const bool stale = i >= 300 && i < 340;  // 40 ticks without new odometry
    if (!stale) odometry = fresh(x, t);
    const Vector6 before = sup.observer().estimate();
    const TickResult& r = sup.tick(t, t, odometry, nullptr);
    const bool taken = r.mode == ControlMode::kControl && !stale;
    if (taken) {
      twin.update(t, odometry.x, u_at_measurement);
      ASSERT_EQ(rig.fake->d, twin.estimate()) << i;
      u_at_measurement = r.u;
    } else {
      ASSERT_EQ(sup.observer().estimate(), before) << i;  // not updated on an old state
    }
    ASSERT_EQ(r.d, twin.estimate()) << i;
    x = plant.step(x, r.u, push);
  }
  EXPECT_GT(sup.observer().force().norm(), 0.1);  // it did learn something
  EXPECT_EQ(sup.observer().rejectionsTotal(), twin.rejectionsTotal());
}

// A vehicle that achieves 0.8 of the thrust it is asked for: the sent thrust is the
// controller's divided by the observer's effectiveness, which learns the 0.8, so the thrust
// achieved becomes the controller's; a thrust that would exceed the bound is clamped to it.
TEST(Supervisor, SendsTheControllersThrustDividedByTheEffectiveness) {
  const NpeSettings& s = test::shipped();
  Rig rig;
  rig.fake->report.u << hoverThrust(), 0.0, 0.0, 0.0;
  Supervisor& sup = *rig.supervisor;
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kTick, 1, s.model.drag_nspm);
  Vector12 x = test::hoverState({0, 0, 1}, 0.0);
  for (long i = 0; i < 256 * 20; ++i) {
    const TickResult& r = sup.tick(i * kTick, i * kTick, fresh(x, i * kTick), nullptr);
    ASSERT_EQ(r.thrust_effectiveness, sup.observer().thrustEffectiveness());
    ASSERT_DOUBLE_EQ(r.u(0), hoverThrust() / r.thrust_effectiveness) << i;
    Vector4 achieved = r.u;
    achieved(0) *= 0.8;
    x = plant.step(x, achieved, Vector6::Zero());
  }
  EXPECT_NEAR(sup.observer().thrustEffectiveness(), 0.8, 2e-3);
  const TickResult& r = sup.tick(20.0, 20.0, fresh(x, 20.0), nullptr);
  EXPECT_NEAR(0.8 * r.u(0), hoverThrust(), 0.02);
  // What the vehicle lacks against the model at the thrust sent: 0.2 of it, downwards.
  EXPECT_NEAR(r.explained(2), -0.2 * r.u(0), 0.02);
  EXPECT_NEAR(r.explained.head<2>().norm(), 0.0, 0.01);
  rig.fake->report.u(0) = 2.0 * hoverThrust();  // the bound: thrust_max_weight = 2
  EXPECT_DOUBLE_EQ(sup.tick(20.01, 20.01, fresh(x, 20.01), nullptr).u(0),
                   s.bounds.thrust_max_weight * hoverThrust());
}
// Odometry 4 ticks late (stamped with its measurement time), commands that change every
// tick, model = plant: the controller gets the state at the tick, predicted from the late
// measurement with the commands sent since (ground truth: the plant's state at the tick,
// integrated finely), not the late state; without compensation it gets the late state.
// The observer takes each measurement once, at its own time: nothing is refused when a tick
// sees the same message again.
TEST(Supervisor, LateOdometryIsPredictedToTheTick) {
  const NpeSettings& s = test::shipped();
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kTick / 20, 1, s.model.drag_nspm);
  for (bool compensate : {true, false}) {
    SupervisorSettings supervision;
    supervision.compensate_odometry_delay = compensate;
    NpeSettings settings = s;
    settings.observer.enabled = false;  // model = plant: nothing to estimate
    Rig rig(supervision, settings);
    Supervisor& sup = *rig.supervisor;
    constexpr int kLate = 4;
    std::vector<Vector12, Eigen::aligned_allocator<Vector12>> truth;
    Vector12 x = test::hoverState({0, 0, 1}, 0.3);
    x[kVx] = 0.5;
    double worst_predicted = 0.0, worst_late = 0.0;
    for (int i = 0; i < 200; ++i) {
      truth.push_back(x);
      // A command that changes every tick: thrust and all three moments.
      rig.fake->report.u << hoverThrust() * (1.0 + 0.2 * std::sin(0.3 * i)),
          0.01 * std::cos(0.2 * i), -0.01 * std::sin(0.25 * i), 0.002;
      OdometryInput o;
      if (i >= kLate) {
        const int m = (i / 2) * 2 - kLate;  // odometry at 128 Hz: ticks see it 1-2 times
        o = fresh(truth[std::max(m, 0)], i * kTick);
        o.delay_s = (i - std::max(m, 0)) * kTick;
      }
      const TickResult& r = sup.tick(i * kTick, i * kTick, o, nullptr);
      if (i >= kLate + 2) {
        ASSERT_EQ(r.mode, ControlMode::kControl);
        const double err = (rig.fake->x - x).cwiseAbs().maxCoeff();
        if (compensate) {
          EXPECT_DOUBLE_EQ(r.predicted_s, o.delay_s);
          worst_predicted = std::max(worst_predicted, err);
          worst_late = std::max(worst_late, (o.x - x).cwiseAbs().maxCoeff());
        } else {
          EXPECT_EQ(rig.fake->x, o.x);
          EXPECT_EQ(r.predicted_s, 0.0);
        }
        EXPECT_DOUBLE_EQ(r.odometry_age_s, o.delay_s);
      }
      for (int k = 0; k < 20; ++k) x = plant.step(x, r.u);
    }
    if (compensate) {
      std::printf("[ measured ] late odometry: predicted state off by %.2e, the late one by %.2e\n",
                  worst_predicted, worst_late);
      EXPECT_LE(worst_predicted, 1e-6);
      EXPECT_GE(worst_late, 1e-3);
    }
    EXPECT_EQ(sup.observer().rejectionsTotal(), 0u);
  }
}

TEST(Supervisor, CountsTicksByControllerAndTracksTheWorkersJobs) {
  Rig rig;
  Supervisor& sup = *rig.supervisor;
  ControlReport& next = rig.fake->report;
  long i = 0;
  auto control = [&](double t) { return sup.tick(t, t, fresh(Vector12::Zero(), t), nullptr); };
  next.controller_id = 0;  // the intermediate controller, posting a job
  next.job_posted = true;
  next.nlp_running = true;
  control(i++ * kTick);
  next.job_posted = false;
  for (; i < 10; ++i) control(i * kTick);  // the job runs
  EXPECT_TRUE(sup.jobs().running);
  sup.tick(i * kTick, 0.0, OdometryInput(), nullptr);  // a safe tick: no step, nothing taken
  ++i;
  EXPECT_TRUE(sup.jobs().running);
  next.controller_id = 7;  // the job's element serves the tick that takes it
  next.nlp_running = false;
  next.job_finished = true;
  next.element_added = true;
  next.job_nlp_ms = 3.5;
  next.job_local_qp_ms = 0.25;
  next.job_add_element_ms = 0.125;
  control(i * kTick);
  const JobRecord& jobs = sup.jobs();
  EXPECT_FALSE(jobs.running);
  EXPECT_DOUBLE_EQ(jobs.job_ms, i * kTick * 1e3);  // posted at t = 0
  EXPECT_EQ(jobs.nlp_ms, 3.5);
  EXPECT_EQ(jobs.local_qp_ms, 0.25);
  EXPECT_EQ(jobs.add_element_ms, 0.125);
  next = ControlReport();  // a baseline
  next.u << 4.0, 0, 0, 0;
  control(++i * kTick);
  const SupervisorCounters& n = sup.counters();
  EXPECT_EQ(n.ticks, 13);
  EXPECT_EQ(n.intermediate_ticks, 10);
  EXPECT_EQ(n.table_ticks, 1);
  EXPECT_EQ(n.safe_ticks, 1);
  EXPECT_EQ(n.jobs_posted, 1);
}

TEST(Supervisor, ANonFiniteCommandBecomesHover) {
  Rig rig;
  rig.fake->report.u(2) = std::numeric_limits<double>::quiet_NaN();
  const TickResult& r = rig.supervisor->tick(0.0, 0.0, fresh(Vector12::Zero(), 0.0), nullptr);
  EXPECT_NEAR(r.u(0), hoverThrust(), 1e-12);
  EXPECT_EQ(r.u.tail<3>(), Eigen::Vector3d::Zero());
}

TEST(Supervisor, RefusesBadSetUp) {
  SupervisorSettings s;
  EXPECT_THROW(Supervisor(nullptr, test::shipped(), s), std::invalid_argument);
  s.odometry_timeout_s = 0.0;
  EXPECT_THROW(Rig{s}, std::invalid_argument);
  s = SupervisorSettings();
  s.hover_hold_time_s = -1.0;
  EXPECT_THROW(Rig{s}, std::invalid_argument);
}

// A whole tick with the PD and the LMPC, on received reference samples: no allocation.
TEST(Supervisor, TickDoesNotAllocate) {
  const NpeSettings& s = test::shipped();
  ReferenceSamples ref;
  ref.count = 3;
  for (int k = 0; k < 3; ++k) {
    ref.time_s[k] = 0.5 * k;
    ref.position_m[k] = Eigen::Vector3d(0.3 * k, 0, 1);
    ref.velocity_mps[k] = Eigen::Vector3d(0.6, 0, 0);
    ref.yaw_rad[k] = 0.1 * k;
  }
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kTick, 1);
  for (const char* name : {"pd", "lmpc"}) {
    SCOPED_TRACE(name);
    Supervisor sup(makeController(name, s, SchedulerOptions()), s, SupervisorSettings());
    Vector12 x = test::hoverState({0, 0, 1}, 0.0);
    sup.tick(0.0, 0.0, fresh(x, 0.0), &ref);  // first touch of every workspace
    g_allocations = 0;
    g_count_allocations = true;
    for (long i = 1; i < 400; ++i) {
      const double t = i * kTick;
      const bool stale = i % 100 > 80;  // safe ticks too
      const TickResult& r = sup.tick(t, t, fresh(x, stale ? 0.0 : t), &ref);
      x = plant.step(x, r.u);
    }
    g_count_allocations = false;
    EXPECT_EQ(g_allocations.load(), 0)
        << (NPE_COUNT_MALLOC ? "operator new + malloc counted" : "operator new counted");
  }
}

}  // namespace
}  // namespace npe

// Tests of the steady-state meter (flight_metrics.h) against hand-computed values.
#include "npe_control/sim/flight_metrics.h"
#include "npe_control/sim/scenario.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace npe {
namespace {

// 0.25 s is exact in binary, so the sample times below are exact and the window's edges are
// hit exactly (the meter's 1e-9 s slack is then not what decides).
constexpr double kDt = 0.25;

const Eigen::Vector3d kA(0.0, 0.0, 1.0);
const Eigen::Vector3d kB(1.0, 0.0, 1.0);
const Eigen::Vector3d kC(1.0, 2.0, 1.5);

// Adds samples at t = t0, t0 + kDt, ..., t1 (inclusive) with the given reference and the
// position r + offset(t).
template <typename Offset>
void addStretch(SteadyStateMeter& m, double t0, double t1, const Eigen::Vector3d& r, double yaw,
                Offset offset) {
  const int n = static_cast<int>(std::lround((t1 - t0) / kDt));
  for (int i = 0; i <= n; ++i) {
    const double t = t0 + i * kDt;
    m.add(t, r, yaw, r + offset(t));
  }
}

// Hold A on [0, 6]: error 0.5 before t = 4, then 0.05 (a 3-4-5 offset) except 0.14 at t = 5.
// With a 2 s window the window is t = 4.0 ... 6.0: 9 samples, mean (8 * 0.05 + 0.14) / 9 =
// 0.06, max 0.14.
Eigen::Vector3d offsetA(double t) {
  if (t < 4.0) return Eigen::Vector3d(0.0, 0.0, 0.5);
  if (t == 5.0) return Eigen::Vector3d(0.0, 0.0, 0.14);
  return Eigen::Vector3d(0.03, 0.04, 0.0);
}
// Hold B on [6.25, 12]: error 1.0 before t = 10, then 0.2.
Eigen::Vector3d offsetB(double t) {
  return t < 10.0 ? Eigen::Vector3d(1.0, 0.0, 0.0) : Eigen::Vector3d(0.0, -0.2, 0.0);
}

TEST(SteadyStateMeter, TwoHoldsWithKnownErrors) {
  SteadyStateMeter m(4.0, 2.0);
  addStretch(m, 0.0, 6.0, kA, 0.0, offsetA);
  addStretch(m, 6.25, 12.0, kB, 0.5, offsetB);
  ASSERT_EQ(m.holds().size(), 1u);  // B is still open
  m.finish();
  ASSERT_EQ(m.holds().size(), 2u);

  const HoldError& a = m.holds()[0];
  EXPECT_DOUBLE_EQ(a.start_s, 0.0);
  EXPECT_DOUBLE_EQ(a.end_s, 6.0);
  EXPECT_EQ(a.ref_position_m, kA);
  EXPECT_DOUBLE_EQ(a.ref_yaw_rad, 0.0);
  EXPECT_EQ(a.window_samples, 9);
  EXPECT_NEAR(a.mean_error_m, 0.06, 1e-12);
  EXPECT_NEAR(a.max_error_m, 0.14, 1e-12);

  const HoldError& b = m.holds()[1];
  EXPECT_DOUBLE_EQ(b.start_s, 6.25);
  EXPECT_DOUBLE_EQ(b.end_s, 12.0);
  EXPECT_EQ(b.ref_position_m, kB);
  EXPECT_DOUBLE_EQ(b.ref_yaw_rad, 0.5);
  EXPECT_EQ(b.window_samples, 9);  // t = 10.0 ... 12.0
  EXPECT_NEAR(b.mean_error_m, 0.2, 1e-12);
  EXPECT_NEAR(b.max_error_m, 0.2, 1e-12);

  EXPECT_NEAR(m.maxError(), 0.2, 1e-12);
  EXPECT_NEAR(m.meanError(), 0.13, 1e-12);

  m.finish();  // idempotent
  EXPECT_EQ(m.holds().size(), 2u);
}

TEST(SteadyStateMeter, WindowIsTheEndOfEachHold) {
  // Error = t inside each hold: the window's mean is the mean of its sample times.
  auto ramp_error = [](double t) { return Eigen::Vector3d(t, 0.0, 0.0); };
  SteadyStateMeter m(4.0, 1.0);
  addStretch(m, 0.0, 5.0, kA, 0.0, ramp_error);    // window 4.0, 4.25, ..., 5.0
  addStretch(m, 5.25, 11.0, kB, 0.0, ramp_error);  // window 10.0 ... 11.0
  m.finish();
  ASSERT_EQ(m.holds().size(), 2u);
  EXPECT_EQ(m.holds()[0].window_samples, 5);
  EXPECT_NEAR(m.holds()[0].mean_error_m, 4.5, 1e-12);
  EXPECT_NEAR(m.holds()[0].max_error_m, 5.0, 1e-12);
  EXPECT_EQ(m.holds()[1].window_samples, 5);
  EXPECT_NEAR(m.holds()[1].mean_error_m, 10.5, 1e-12);
  EXPECT_NEAR(m.holds()[1].max_error_m, 11.0, 1e-12);
  EXPECT_NEAR(m.maxError(), 10.5, 1e-12);
  EXPECT_NEAR(m.meanError(), 7.5, 1e-12);
}

TEST(SteadyStateMeter, WindowLongerThanTheHoldAndZeroWindow) {
  auto ramp_error = [](double t) { return Eigen::Vector3d(0.0, 0.0, t); };
  {
    SteadyStateMeter m(1.0, 10.0);  // the window covers the whole hold
    addStretch(m, 0.0, 2.0, kA, 0.0, ramp_error);
    m.finish();
    ASSERT_EQ(m.holds().size(), 1u);
    EXPECT_EQ(m.holds()[0].window_samples, 9);
    EXPECT_NEAR(m.holds()[0].mean_error_m, 1.0, 1e-12);
  }
  {
    SteadyStateMeter m(1.0, 0.0);  // the last sample alone
    addStretch(m, 0.0, 2.0, kA, 0.0, ramp_error);
    m.finish();
    ASSERT_EQ(m.holds().size(), 1u);
    EXPECT_EQ(m.holds()[0].window_samples, 1);
    EXPECT_NEAR(m.holds()[0].mean_error_m, 2.0, 1e-12);
  }
}

TEST(SteadyStateMeter, EndMarginMovesTheWindowBeforeTheStep) {
  // Error = t: a margin of 0.5 s and a 2 s window on [0, 6] average t = 3.5 ... 5.5.
  auto ramp_error = [](double t) { return Eigen::Vector3d(0.0, t, 0.0); };
  SteadyStateMeter m(4.0, 2.0, 0.5);
  addStretch(m, 0.0, 6.0, kA, 0.0, ramp_error);
  addStretch(m, 6.25, 12.0, kB, 0.0, ramp_error);  // 9.5 ... 11.5
  m.finish();
  ASSERT_EQ(m.holds().size(), 2u);
  EXPECT_DOUBLE_EQ(m.holds()[0].end_s, 6.0);  // the hold itself is unchanged
  EXPECT_EQ(m.holds()[0].window_samples, 9);
  EXPECT_NEAR(m.holds()[0].mean_error_m, 4.5, 1e-12);
  EXPECT_NEAR(m.holds()[0].max_error_m, 5.5, 1e-12);
  EXPECT_EQ(m.holds()[1].window_samples, 9);
  EXPECT_NEAR(m.holds()[1].mean_error_m, 10.5, 1e-12);
  EXPECT_NEAR(m.maxError(), 10.5, 1e-12);
}

TEST(SteadyStateMeter, EndMarginWithCoarseSamples) {
  // Samples 1 s apart, window 0.5 s ending 0.25 s before the end: no sample inside it, so
  // the last sample at or before end - 0.25 is used (t = 9 for the hold [0, 10]).
  SteadyStateMeter m(4.0, 0.5, 0.25);
  for (int i = 0; i <= 10; ++i) m.add(i, kA, 0.0, kA + Eigen::Vector3d(0.01 * i, 0.0, 0.0));
  m.finish();
  ASSERT_EQ(m.holds().size(), 1u);
  EXPECT_EQ(m.holds()[0].window_samples, 1);
  EXPECT_NEAR(m.holds()[0].mean_error_m, 0.09, 1e-12);
}

TEST(SteadyStateMeter, EndMarginLongerThanTheHold) {
  // min_hold 1 s but margin 3 s: a hold must last 3 s.
  auto tenth = [](double) { return Eigen::Vector3d(0.1, 0.0, 0.0); };
  SteadyStateMeter m(1.0, 1.0, 3.0);
  addStretch(m, 0.0, 2.0, kA, 0.0, tenth);    // 2 s: too short for the margin
  addStretch(m, 2.25, 5.25, kB, 0.0, tenth);  // 3 s: counts, the window is its first sample
  m.finish();
  ASSERT_EQ(m.holds().size(), 1u);
  EXPECT_EQ(m.holds()[0].ref_position_m, kB);
  EXPECT_EQ(m.holds()[0].window_samples, 1);
  EXPECT_NEAR(m.holds()[0].mean_error_m, 0.1, 1e-12);
}

TEST(SteadyStateMeter, HoldTooShortDoesNotCount) {
  auto zero = [](double) { return Eigen::Vector3d::Zero().eval(); };
  auto tenth = [](double) { return Eigen::Vector3d(0.1, 0.0, 0.0); };
  SteadyStateMeter m(4.0, 2.0);
  addStretch(m, 0.0, 6.0, kA, 0.0, tenth);  // 6 s: counts
  addStretch(m, 6.25, 10.0, kB, 0.0, [](double) { return Eigen::Vector3d(5.0, 0.0, 0.0); });
  // 3.75 s above: too short, its large error does not count
  addStretch(m, 10.25, 14.25, kC, 0.0, zero);  // exactly 4.0 s: counts
  addStretch(m, 14.5, 18.25, kA, 0.0, tenth);  // 3.75 s at the end: too short
  m.finish();
  ASSERT_EQ(m.holds().size(), 2u);
  EXPECT_EQ(m.holds()[0].ref_position_m, kA);
  EXPECT_EQ(m.holds()[1].ref_position_m, kC);
  EXPECT_DOUBLE_EQ(m.holds()[1].start_s, 10.25);
  EXPECT_DOUBLE_EQ(m.holds()[1].end_s, 14.25);
  EXPECT_NEAR(m.maxError(), 0.1, 1e-12);
  EXPECT_NEAR(m.meanError(), 0.05, 1e-12);
}

TEST(SteadyStateMeter, RampHasNoHolds) {
  SteadyStateMeter m(4.0, 2.0);
  for (int i = 0; i <= 400; ++i) {  // 100 s of a reference moving 0.05 m per sample
    const double t = i * kDt;
    const Eigen::Vector3d r(0.2 * t, 0.0, 1.0);
    m.add(t, r, 0.0, r + Eigen::Vector3d(0.0, 0.0, 0.3));
  }
  m.finish();
  EXPECT_TRUE(m.holds().empty());
  EXPECT_TRUE(std::isnan(m.maxError()));
  EXPECT_TRUE(std::isnan(m.meanError()));
}

TEST(SteadyStateMeter, NoSamplesNoHolds) {
  SteadyStateMeter m;
  m.finish();
  EXPECT_TRUE(m.holds().empty());
  EXPECT_TRUE(std::isnan(m.maxError()));
  EXPECT_TRUE(std::isnan(m.meanError()));
}

TEST(SteadyStateMeter, YawChangeSplitsAHoldAndWrapsAtPi) {
  auto tenth = [](double) { return Eigen::Vector3d(0.1, 0.0, 0.0); };
  auto fifth = [](double) { return Eigen::Vector3d(0.0, 0.2, 0.0); };
  SteadyStateMeter m(4.0, 2.0);
  addStretch(m, 0.0, 5.0, kA, 0.0, tenth);
  addStretch(m, 5.25, 10.0, kA, 1.5, fifth);  // same position, new yaw: a new hold
  // pi and -pi are the same yaw: one hold from 10.25 to 20.0.
  addStretch(m, 10.25, 15.0, kA, M_PI, tenth);
  addStretch(m, 15.25, 20.0, kA, -M_PI, tenth);
  m.finish();
  ASSERT_EQ(m.holds().size(), 3u);
  EXPECT_DOUBLE_EQ(m.holds()[1].ref_yaw_rad, 1.5);
  EXPECT_NEAR(m.holds()[1].mean_error_m, 0.2, 1e-12);
  EXPECT_DOUBLE_EQ(m.holds()[2].start_s, 10.25);
  EXPECT_DOUBLE_EQ(m.holds()[2].end_s, 20.0);
  EXPECT_NEAR(m.maxError(), 0.2, 1e-12);
}

TEST(SteadyStateMeter, ChangesBelowTheToleranceAreConstant) {
  SteadyStateMeter m(4.0, 2.0);
  for (int i = 0; i <= 24; ++i) {  // 6 s, the reference jittering by 1e-12 m and rad
    const double t = i * kDt;
    const double jitter = (i % 2) * 1e-12;
    const Eigen::Vector3d r = kA + Eigen::Vector3d::Constant(jitter);
    m.add(t, r, 0.3 + jitter, kA + Eigen::Vector3d(0.0, 0.0, 0.01));
  }
  m.finish();
  ASSERT_EQ(m.holds().size(), 1u);
  EXPECT_NEAR(m.holds()[0].mean_error_m, 0.01, 1e-9);
}

TEST(SteadyStateMeter, NonFiniteSampleClosesTheStretch) {
  auto tenth = [](double) { return Eigen::Vector3d(0.1, 0.0, 0.0); };
  SteadyStateMeter m(4.0, 2.0);
  addStretch(m, 0.0, 5.0, kA, 0.0, tenth);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  m.add(5.25, kA, 0.0, Eigen::Vector3d(nan, 0.0, 0.0));  // closes [0, 5]
  ASSERT_EQ(m.holds().size(), 1u);
  EXPECT_DOUBLE_EQ(m.holds()[0].end_s, 5.0);
  addStretch(m, 5.5, 8.0, kA, 0.0, tenth);  // a new stretch of 2.5 s: too short
  m.finish();
  EXPECT_EQ(m.holds().size(), 1u);
  EXPECT_NEAR(m.maxError(), 0.1, 1e-12);
}

TEST(SteadyStateMeter, RejectsBadArguments) {
  EXPECT_THROW(SteadyStateMeter(-1.0, 2.0), std::invalid_argument);
  EXPECT_THROW(SteadyStateMeter(4.0, -0.5), std::invalid_argument);
  EXPECT_THROW(SteadyStateMeter(std::numeric_limits<double>::infinity(), 2.0),
               std::invalid_argument);
  EXPECT_THROW(SteadyStateMeter(4.0, 2.0, -0.1), std::invalid_argument);
  EXPECT_THROW(SteadyStateMeter(4.0, 2.0, std::numeric_limits<double>::quiet_NaN()),
               std::invalid_argument);
  SteadyStateMeter m;
  m.add(1.0, kA, 0.0, kA);
  EXPECT_THROW(m.add(1.0, kA, 0.0, kA), std::invalid_argument);  // time must increase
  EXPECT_THROW(m.add(0.5, kA, 0.0, kA), std::invalid_argument);
}

// A takeoff-and-land reference sampled at 200 Hz as npe_eval does (t = i * 5 ms, not exact
// in binary): every 6.5 s hold counts, the 2 s window holds 401 samples.
TEST(SteadyStateMeter, SetpointReferenceAt200Hz) {
  const Reference ref = Reference::setpoints(
      {{Eigen::Vector3d(0.0, 0.0, 1.5), 0.0, 6.5}, {Eigen::Vector3d(0.0, 0.0, 0.0), 0.0, 6.5}}, 2,
      Eigen::Vector3d::Zero(), 0.0);
  SteadyStateMeter m;
  const Eigen::Vector3d offset(0.003, 0.0, -0.004);  // 5 mm
  for (long i = 1; i <= 5200; ++i) {                 // 26 s
    const double t = i * 0.005;
    const ReferencePoint r = ref.sample(t);
    m.add(t, r.position_m, r.yaw_rad, r.position_m + offset);
  }
  m.finish();
  ASSERT_EQ(m.holds().size(), 4u);
  for (const HoldError& h : m.holds()) {
    EXPECT_NEAR(h.end_s - h.start_s, 6.5, 0.011);
    EXPECT_EQ(h.window_samples, 401);
    EXPECT_NEAR(h.mean_error_m, 0.005, 1e-12);
  }
  EXPECT_NEAR(m.holds()[0].ref_position_m.z(), 1.5, 1e-12);
  EXPECT_NEAR(m.holds()[1].ref_position_m.z(), 0.0, 1e-12);
  EXPECT_NEAR(m.maxError(), 0.005, 1e-12);

  // The same with the window ending 0.25 s before each step: 401 samples still.
  SteadyStateMeter early(4.0, 2.0, 0.25);
  for (long i = 1; i <= 5200; ++i) {
    const double t = i * 0.005;
    const ReferencePoint r = ref.sample(t);
    early.add(t, r.position_m, r.yaw_rad, r.position_m + offset);
  }
  early.finish();
  ASSERT_EQ(early.holds().size(), 4u);
  for (const HoldError& h : early.holds()) EXPECT_EQ(h.window_samples, 401);
}

// The report scenarios have the holds they promise: the reference alone, sampled at 200 Hz
// for the whole flight (the flown position = the reference), is metered with the defaults.
TEST(SteadyStateMeter, ReportScenariosHaveTheirHolds) {
  struct Expect {
    const char* name;
    size_t holds;
    double min_hold_s;
  };
  for (const Expect& e : {Expect{"yaw_turns", 6, 5.0}, Expect{"lateral_steps", 6, 5.0},
                          Expect{"heavy_mismatch", 4, 6.0}, Expect{"figure8_fast", 0, 0.0},
                          Expect{"takeoff_land", 16, 6.0}, Expect{"lissajous", 0, 0.0}}) {
    SCOPED_TRACE(e.name);
    const Scenario sc =
        loadScenario(std::string(NPE_SOURCE_DIR) + "/config/scenarios/" + e.name + ".yaml");
    SteadyStateMeter m;
    const long ticks = std::lround(sc.duration_s / 0.005);
    for (long i = 1; i <= ticks; ++i) {
      const ReferencePoint r = sc.reference.sample(i * 0.005);
      m.add(i * 0.005, r.position_m, r.yaw_rad, r.position_m);
    }
    m.finish();
    EXPECT_EQ(m.holds().size(), e.holds);
    for (const HoldError& h : m.holds()) {
      EXPECT_GE(h.end_s - h.start_s, e.min_hold_s - 0.011);
      EXPECT_EQ(h.mean_error_m, 0.0);
    }
    if (std::string(e.name) != "takeoff_land") {
      EXPECT_LE(sc.duration_s, 60.0);  // report flights are at most a minute
    }
    if (sc.reference.type() == Reference::Type::kSetpoints) {
      EXPECT_NEAR(sc.reference.naturalDuration(), sc.duration_s, 1e-9);
    }
  }
}

}  // namespace
}  // namespace npe

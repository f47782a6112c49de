// The reference samples every controller is given: ReferenceSamples' interpolation and
// sampleHorizon(), against values worked out by hand.
#include "npe_control/core/reference.h"

#include <gtest/gtest.h>

#include <cmath>

namespace npe {
namespace {

// p(t) = (t, 2 t, -t), v = (1, 2, -1), yaw = 0.1 t: known at every time.
class Ramp final : public ReferenceSource {
 public:
  ReferencePoint sample(double t) const override {
    ReferencePoint r;
    r.position_m = Eigen::Vector3d(t, 2 * t, -t);
    r.velocity_mps = Eigen::Vector3d(1, 2, -1);
    r.yaw_rad = 0.1 * t;
    return r;
  }
};

TEST(Reference, HorizonSamplesAreOneStepApartStartingOneStepAhead) {
  Eigen::VectorXd refs = Eigen::VectorXd::Constant(12 * 4, 7.0);  // stale entries
  sampleHorizon(Ramp(), 2.0, 0.25, refs);
  for (int k = 1; k <= 4; ++k) {
    const auto r = refs.segment<12>(12 * (k - 1));
    const double t = 2.0 + 0.25 * k;
    EXPECT_DOUBLE_EQ(r(kPx), t);
    EXPECT_DOUBLE_EQ(r(kPy), 2 * t);
    EXPECT_DOUBLE_EQ(r(kPz), -t);
    EXPECT_EQ(r.segment<3>(kVx), Eigen::Vector3d(1, 2, -1));
    EXPECT_DOUBLE_EQ(r(kYaw), 0.1 * t);
    // Roll, pitch and rates are 0 whatever refs held before.
    EXPECT_EQ(r(kRoll), 0.0);
    EXPECT_EQ(r(kPitch), 0.0);
    EXPECT_EQ(r.segment<3>(kWx), Eigen::Vector3d::Zero());
  }
}

// Samples at t = 10, 11, 11, 13: positions 0, 1, 5, 7 along x, velocities 1, 1, 2, 0.
ReferenceSamples fourSamples() {
  ReferenceSamples ref;
  ref.count = 4;
  const double times[] = {10.0, 11.0, 11.0, 13.0}, xs[] = {0.0, 1.0, 5.0, 7.0};
  const double vs[] = {1.0, 1.0, 2.0, 0.0}, yaws[] = {0.0, 0.5, 0.5, 1.5};
  for (int k = 0; k < 4; ++k) {
    ref.time_s[k] = times[k];
    ref.position_m[k] = Eigen::Vector3d(xs[k], 0, 1);
    ref.velocity_mps[k] = Eigen::Vector3d(vs[k], 0, 0);
    ref.yaw_rad[k] = yaws[k];
  }
  return ref;
}

TEST(Reference, SamplesAreInterpolatedAndClampedAtBothEnds) {
  const ReferenceSamples ref = fourSamples();
  EXPECT_EQ(ref.sample(9.0).position_m, Eigen::Vector3d(0, 0, 1));  // before: the first
  EXPECT_EQ(ref.sample(10.0).position_m, Eigen::Vector3d(0, 0, 1));
  const ReferencePoint a = ref.sample(10.25);  // a quarter into [10, 11]
  EXPECT_DOUBLE_EQ(a.position_m.x(), 0.25);
  EXPECT_DOUBLE_EQ(a.velocity_mps.x(), 1.0);
  EXPECT_DOUBLE_EQ(a.yaw_rad, 0.125);
  // At the repeated time 11 the later segment [11, 13] starts: its first sample.
  EXPECT_DOUBLE_EQ(ref.sample(11.0).position_m.x(), 5.0);
  const ReferencePoint b = ref.sample(12.5);  // three quarters into [11, 13]
  EXPECT_DOUBLE_EQ(b.position_m.x(), 6.5);
  EXPECT_DOUBLE_EQ(b.velocity_mps.x(), 0.5);
  EXPECT_DOUBLE_EQ(b.yaw_rad, 1.25);
  EXPECT_EQ(ref.sample(13.0).position_m, Eigen::Vector3d(7, 0, 1));  // after: the last
  EXPECT_EQ(ref.sample(99.0).velocity_mps, Eigen::Vector3d::Zero());
  EXPECT_EQ(ReferenceSamples().sample(1.0).position_m, Eigen::Vector3d::Zero());  // none yet
}

TEST(Reference, ASingleSampleIsASetpoint) {
  ReferenceSamples ref;
  ref.count = 1;
  ref.time_s[0] = 10.0;
  ref.position_m[0] = Eigen::Vector3d(0, 0, 1.5);
  ref.velocity_mps[0] = Eigen::Vector3d(3, 0, 0);  // ignored: a setpoint does not move
  ref.yaw_rad[0] = 0.7 + 2 * M_PI;
  Eigen::VectorXd refs(12 * 10);
  sampleHorizon(ref, 100.0, 0.02, refs);
  for (int k = 0; k < 10; ++k) {
    EXPECT_DOUBLE_EQ(refs(12 * k + kPz), 1.5);
    EXPECT_NEAR(refs(12 * k + kYaw), 0.7, 1e-12);  // wrapped
    EXPECT_EQ(refs(12 * k + kVx), 0.0);
  }
}

TEST(Reference, YawIsInterpolatedThroughPiNotThroughZero) {
  ReferenceSamples ref;  // 3.0 rad to -3.0 + 2 pi rad (unwrapped) over one second
  ref.count = 2;
  ref.time_s = {1.0, 2.0};
  ref.position_m[0] = ref.position_m[1] = Eigen::Vector3d::Zero();
  ref.velocity_mps[0] = ref.velocity_mps[1] = Eigen::Vector3d::Zero();
  ref.yaw_rad[0] = 3.0;
  ref.yaw_rad[1] = -3.0 + 2 * M_PI;
  EXPECT_NEAR(std::abs(ref.sample(1.5).yaw_rad), M_PI, 1e-9);
  EXPECT_NEAR(ref.sample(1.75).yaw_rad, 3.0 + 0.75 * (2 * M_PI - 6.0) - 2 * M_PI,
              1e-12);  // wrapped
}

}  // namespace
}  // namespace npe

// PdController (the cascaded PD baseline): exact hover at the reference, saturation of
// every output, the tilt limit, the ZYX attitude formula, fail-safe on bad input, and
// closed-loop takeoff and lateral step on the nonlinear model at 200 Hz, no allocation.
#include "npe_control/core/model.h"
#include "npe_control/core/pd_controller.h"
#include "npe_control/core/settings.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <new>
#include <random>
#include <string>
#include <vector>

#include "../common/alloc_counter.h"  // after all system and Eigen headers

namespace npe {
namespace {

using test::hoverState;
using test::kConfig;
using test::shipped;

bool withinBounds(const Vector4& u, const PdController& pd) {
  return u.allFinite() && (u.array() >= pd.uMin().array()).all() &&
         (u.array() <= pd.uMax().array()).all();
}

TEST(PdController, AtTheReferenceReturnsHoverThrust) {
  PdController pd(shipped());
  const double mg = shipped().vehicle.mass_kg * shipped().model.gravity_mps2;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector3d p(5 * u(rng), 5 * u(rng), 2 + u(rng));
    const double yaw = 3 * u(rng);
    Vector4 cmd;
    pd.compute(hoverState(p, yaw), p, Eigen::Vector3d::Zero(), yaw + 2 * M_PI, cmd);
    EXPECT_NEAR(cmd[0], mg, 1e-12);
    EXPECT_NEAR(cmd.tail<3>().norm(), 0.0, 1e-12);
    EXPECT_FALSE(pd.info().saturated);
  }
}

TEST(PdController, DesiredAttitudePointsTheThrustAlongTheDesiredAcceleration) {
  // Ground truth: Rz(yaw_ref) Ry(pitch_d) Rx(roll_d) e3 must be a / |a|, for any yaw.
  PdController pd(shipped());
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    const Vector12 x = hoverState(Eigen::Vector3d(u(rng), u(rng), 1 + u(rng)), 3 * u(rng));
    const Eigen::Vector3d p_ref = x.segment<3>(kPx) + 0.1 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    const double yaw_ref = 3 * u(rng);
    Vector4 cmd;
    pd.compute(x, p_ref, Eigen::Vector3d::Zero(), yaw_ref, cmd);
    const PdInfo& info = pd.info();
    const Eigen::Vector3d dir =
        rotationFromEuler(info.roll_des_rad, info.pitch_des_rad, yaw_ref).col(2);
    EXPECT_LE((dir - info.acceleration.normalized()).norm(), 1e-12);
  }
}

TEST(PdController, OutputsAreSaturatedAndTiltIsLimited) {
  PdController pd(shipped());
  const double tilt = shipped().pd.max_tilt_rad;
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int saturated = 0, tilt_limited = 0;
  for (int i = 0; i < 500; ++i) {
    Vector12 x;
    for (int j = 0; j < kNx; ++j) x[j] = 5 * u(rng);
    x[kRoll] = 1.2 * u(rng);
    x[kPitch] = 1.2 * u(rng);
    const Eigen::Vector3d p_ref(10 * u(rng), 10 * u(rng), 10 * u(rng));
    const Eigen::Vector3d v_ref(3 * u(rng), 3 * u(rng), u(rng));
    Vector4 cmd;
    pd.compute(x, p_ref, v_ref, 3 * u(rng), cmd);
    EXPECT_TRUE(withinBounds(cmd, pd)) << cmd.transpose();
    EXPECT_LE(std::abs(pd.info().roll_des_rad), tilt + 1e-12);
    EXPECT_LE(std::abs(pd.info().pitch_des_rad), tilt + 1e-12);
    const Eigen::Vector3d a = pd.info().acceleration;
    EXPECT_LE(std::atan2(a.head<2>().norm(), a.z()), tilt + 1e-12);
    saturated += pd.info().saturated;
    tilt_limited += pd.info().tilt_limited;
  }
  EXPECT_GT(saturated, 100);  // the test does reach the bounds
  EXPECT_GT(tilt_limited, 100);
}

TEST(PdController, NonFiniteInputGivesHover) {
  PdController pd(shipped());
  Vector12 x = hoverState(Eigen::Vector3d(0, 0, 1), 0.0);
  x[kVx] = std::numeric_limits<double>::quiet_NaN();
  Vector4 cmd;
  pd.compute(x, Eigen::Vector3d(0, 0, 1), Eigen::Vector3d::Zero(), 0.0, cmd);
  EXPECT_TRUE(pd.info().fallback);
  EXPECT_TRUE(withinBounds(cmd, pd));
  EXPECT_NEAR(cmd[0], shipped().vehicle.mass_kg * shipped().model.gravity_mps2, 1e-12);
  EXPECT_EQ(cmd.tail<3>().norm(), 0.0);
}

// Angle between body z and world z [rad]; bounds |roll| and |pitch| from above.
double tiltAngle(double roll, double pitch) {
  return std::acos(std::min(1.0, std::cos(roll) * std::cos(pitch)));
}

using States = std::vector<Vector12, Eigen::aligned_allocator<Vector12>>;

States flyPd(const Vector12& x0, const Eigen::Vector3d& p_ref, double yaw_ref, double duration_s,
             double* max_cmd_tilt) {
  const NpeSettings& s = shipped();
  constexpr double kDt = 0.005;
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kDt, 1, s.model.drag_nspm);
  PdController pd(s);
  States xs{x0};
  Vector12 x = x0;
  *max_cmd_tilt = 0.0;
  for (int t = 0; t < static_cast<int>(std::lround(duration_s / kDt)); ++t) {
    Vector4 u;
    pd.compute(x, p_ref, Eigen::Vector3d::Zero(), yaw_ref, u);
    EXPECT_TRUE(withinBounds(u, pd));
    *max_cmd_tilt =
        std::max(*max_cmd_tilt, tiltAngle(pd.info().roll_des_rad, pd.info().pitch_des_rad));
    x = plant.step(x, u);
    xs.push_back(x);
  }
  return xs;
}

TEST(PdController, TakesOffAndHolds) {
  const Eigen::Vector3d target(0, 0, 1.5);
  double cmd_tilt;
  const States xs = flyPd(hoverState(Eigen::Vector3d::Zero(), 0.7), target, 0.7, 8.0, &cmd_tilt);
  double err_late = 0.0;
  for (std::size_t t = 0; t < xs.size(); ++t)
    if (t * 0.005 >= 5.0) err_late = std::max(err_late, (xs[t].segment<3>(kPx) - target).norm());
  EXPECT_LE(err_late, 0.10);
}

TEST(PdController, LateralStepRespectsTheTiltLimit) {
  const NpeSettings& s = shipped();
  for (double yaw : {0.0, 0.8, -2.5}) {
    const Eigen::Vector3d target(2.0, 0.0, 1.0);
    double cmd_tilt;
    const States xs = flyPd(hoverState(Eigen::Vector3d(0, 0, 1), yaw), target, yaw, 8.0, &cmd_tilt);
    double tilt = 0.0;
    for (const Vector12& x : xs) tilt = std::max(tilt, tiltAngle(x[kRoll], x[kPitch]));
    EXPECT_LE(cmd_tilt, s.pd.max_tilt_rad + 1e-12);
    EXPECT_GT(cmd_tilt, 0.9 * s.pd.max_tilt_rad) << "the step does not reach the limit";
    // The attitude loop tracks the commanded tilt closely (critically damped gains).
    EXPECT_LE(tilt, s.pd.max_tilt_rad + 1e-3) << "yaw " << yaw;
    EXPECT_LE((xs.back().segment<3>(kPx) - target).norm(), 0.05) << "yaw " << yaw;
    EXPECT_LE(std::abs(wrapAngle(xs.back()[kYaw] - yaw)), 0.01);
  }
}

TEST(PdController, NoAllocationInCompute) {
  PdController pd(shipped());
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> xs(100);
  for (Vector12& x : xs)
    for (int j = 0; j < kNx; ++j) x[j] = 3 * u(rng);
  Vector4 cmd;
  g_allocations = 0;
  g_count_allocations = true;
  for (const Vector12& x : xs)
    pd.compute(x, Eigen::Vector3d(1, 2, 3), Eigen::Vector3d::Zero(), 0.3, cmd);
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
}

}  // namespace
}  // namespace npe

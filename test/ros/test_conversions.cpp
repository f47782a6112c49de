// Message <-> state conversions of the ROS layer (no roscore needed).
#include "npe_control/node/conversions.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace npe {
namespace {

TEST(Conversions, EulerRoundTrip) {
  for (double roll : {-1.0, -0.3, 0.0, 0.5})
    for (double pitch : {-1.2, 0.0, 0.4})
      for (double yaw : {-3.0, -1.0, 0.0, 2.0, 3.1}) {
        const Eigen::Vector3d e = eulerZyxFromQuaternion(quaternionFromEulerZyx(roll, pitch, yaw));
        EXPECT_NEAR(e(0), roll, 1e-12);
        EXPECT_NEAR(e(1), pitch, 1e-12);
        EXPECT_NEAR(e(2), yaw, 1e-12);
        // Same rotation as the model's.
        const Eigen::Matrix3d R = quaternionFromEulerZyx(roll, pitch, yaw).toRotationMatrix();
        EXPECT_LT((R - rotationFromEuler(roll, pitch, yaw)).norm(), 1e-12);
      }
}

TEST(Conversions, OdometryRoundTripConvertsBodyRates) {
  Vector12 x;
  x << 1, 2, 3, 0.1, -0.2, 0.3, 0.2, -0.3, 1.4, 0.5, -0.6, 0.7;
  nav_msgs::Odometry msg;
  odometryFromState(x, msg);
  // The twist is in the world frame: angular = R w_body.
  const Eigen::Vector3d w_world = rotationFromEuler(0.2, -0.3, 1.4) * x.segment<3>(kWx);
  EXPECT_NEAR(msg.twist.twist.angular.x, w_world(0), 1e-12);
  EXPECT_NEAR(msg.twist.twist.angular.z, w_world(2), 1e-12);
  Vector12 y;
  ASSERT_EQ(stateFromOdometry(msg, y), OdometryCheck::kOk);
  EXPECT_LT((x - y).norm(), 1e-12);
}

TEST(Conversions, OdometryRefusesGarbage) {
  Vector12 x = Vector12::Constant(7.0), y = x;
  nav_msgs::Odometry msg;
  msg.pose.pose.orientation.w = 1.0;
  msg.pose.pose.position.z = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(stateFromOdometry(msg, y), OdometryCheck::kNonFinite);
  msg.pose.pose.position.z = 0.0;
  msg.twist.twist.angular.y = std::numeric_limits<double>::infinity();
  EXPECT_EQ(stateFromOdometry(msg, y), OdometryCheck::kNonFinite);
  msg.twist.twist.angular.y = 0.0;
  msg.pose.pose.orientation.w = 0.0;  // zero quaternion
  EXPECT_EQ(stateFromOdometry(msg, y), OdometryCheck::kBadQuaternion);
  EXPECT_EQ(x, y);  // untouched
}

TEST(Conversions, WrenchRoundTrip) {
  Vector4 u(9.0, 0.1, -0.2, 0.03), v;
  geometry_msgs::Wrench w;
  wrenchFromInput(u, w);
  EXPECT_EQ(w.force.z, 9.0);
  EXPECT_EQ(w.force.x, 0.0);
  ASSERT_TRUE(inputFromWrench(w, v));
  EXPECT_EQ(u, v);
  w.torque.x = std::nan("");
  EXPECT_FALSE(inputFromWrench(w, v));
}

TEST(Conversions, SetpointIsHeldOverTheHorizon) {
  geometry_msgs::PoseStamped pose;
  pose.header.stamp = ros::Time(10.0);
  pose.pose.position.z = 1.5;
  const Eigen::Quaterniond q = quaternionFromEulerZyx(0, 0, 0.7);
  pose.pose.orientation.w = q.w();
  pose.pose.orientation.z = q.z();
  ReferenceSamples ref;
  ASSERT_EQ(referenceFromPose(pose, ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12 * 10);
  sampleReference(ref, 100.0, 0.02, 10, refs);
  for (int k = 0; k < 10; ++k) {
    EXPECT_DOUBLE_EQ(refs(12 * k + kPz), 1.5);
    EXPECT_NEAR(refs(12 * k + kYaw), 0.7, 1e-12);
    EXPECT_EQ(refs(12 * k + kVx), 0.0);
  }
}

TEST(Conversions, TrajectoryIsResampledAtTheHorizonTimes) {
  // Points at stamp + k dt with p = (t, 0, 0) and v = (1, 0, 0): a ramp.
  trajectory_msgs::MultiDOFJointTrajectory msg;
  msg.header.stamp = ros::Time(50.0);
  msg.points.resize(10);
  for (int k = 1; k <= 10; ++k)
    trajectoryPoint(Eigen::Vector3d(50.0 + 0.02 * k, 0, 0), Eigen::Vector3d(1, 0, 0), 3.1, 0.02 * k,
                    msg.points[k - 1]);
  ReferenceSamples ref;
  ASSERT_EQ(referenceFromTrajectory(msg, 0.0, ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12 * 10);
  const double t = 50.013;  // 13 ms after the stamp: between the samples
  sampleReference(ref, t, 0.02, 10, refs);
  for (int k = 1; k <= 9; ++k) {  // inside the samples: exact on a ramp
    EXPECT_NEAR(refs(12 * (k - 1) + kPx), t + 0.02 * k, 1e-9) << k;
    EXPECT_NEAR(refs(12 * (k - 1) + kVx), 1.0, 1e-12);
    EXPECT_NEAR(refs(12 * (k - 1) + kYaw), 3.1, 1e-9);
  }
  EXPECT_NEAR(refs(12 * 9 + kPx), 50.2, 1e-9);  // past the last sample: clamped

  msg.points[3].transforms[0].translation.y = std::nan("");
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, ref), ReferenceCheck::kNonFinite);
  msg.points.clear();
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, ref), ReferenceCheck::kEmpty);
}

TEST(Conversions, YawIsUnwrappedBetweenSamples) {
  trajectory_msgs::MultiDOFJointTrajectory msg;
  msg.header.stamp = ros::Time(1.0);
  msg.points.resize(2);
  trajectoryPoint(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 3.0, 0.0, msg.points[0]);
  trajectoryPoint(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), -3.0, 1.0, msg.points[1]);
  ReferenceSamples ref;
  ASSERT_EQ(referenceFromTrajectory(msg, 0.0, ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12);
  sampleReference(ref, 1.5 - 0.02, 0.02, 1, refs);  // halfway: through pi, not through 0
  EXPECT_NEAR(std::abs(refs(kYaw)), M_PI, 1e-9);
}

}  // namespace
}  // namespace npe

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

// Ground truth written out here, independently of conversions.cpp and the model: R =
// Rz(yaw) Ry(pitch) Rx(roll) term by term, and its quaternion from the half angles.
Eigen::Matrix3d handRotation(double r, double p, double y) {
  const double cr = std::cos(r), sr = std::sin(r), cp = std::cos(p), sp = std::sin(p);
  const double cy = std::cos(y), sy = std::sin(y);
  Eigen::Matrix3d R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,  //
      sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,   //
      -sp, cp * sr, cp * cr;
  return R;
}

geometry_msgs::Quaternion handQuaternion(double r, double p, double y) {
  const double cr = std::cos(r / 2), sr = std::sin(r / 2), cp = std::cos(p / 2);
  const double sp = std::sin(p / 2), cy = std::cos(y / 2), sy = std::sin(y / 2);
  geometry_msgs::Quaternion q;
  q.w = cr * cp * cy + sr * sp * sy;
  q.x = sr * cp * cy - cr * sp * sy;
  q.y = cr * sp * cy + sr * cp * sy;
  q.z = cr * cp * sy - sr * sp * cy;
  return q;
}

Eigen::Vector3d linearOf(const nav_msgs::Odometry& m) {
  return Eigen::Vector3d(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z);
}
Eigen::Vector3d angularOf(const nav_msgs::Odometry& m) {
  return Eigen::Vector3d(m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z);
}

// A vehicle yawed by +90 deg flying along world +x moves along its own -y (right-handed,
// z up), and a pure yaw rate is the same about body and world z: the convention by hand.
TEST(Conversions, ChildFrameTwistAtYaw90) {
  Vector12 x = Vector12::Zero();
  x(kVx) = 1.0;
  x(kYaw) = M_PI / 2;
  x(kWz) = 0.4;
  nav_msgs::Odometry msg;
  odometryFromState(x, TwistFrame::kChild, msg);
  EXPECT_NEAR(msg.twist.twist.linear.x, 0.0, 1e-15);
  EXPECT_NEAR(msg.twist.twist.linear.y, -1.0, 1e-15);
  EXPECT_NEAR(msg.twist.twist.linear.z, 0.0, 1e-15);
  EXPECT_NEAR(msg.twist.twist.angular.z, 0.4, 1e-15);
  odometryFromState(x, TwistFrame::kWorld, msg);
  EXPECT_NEAR(msg.twist.twist.linear.x, 1.0, 1e-15);
  EXPECT_NEAR(msg.twist.twist.linear.y, 0.0, 1e-15);
}

// A known attitude (roll, pitch and yaw all non-zero), world velocity and body
// rate; for each setting of odometry_twist_frame the simulator's writer produces the twist
// computed by hand, the controller's reader recovers the state from a message built by hand
// (to 1e-12), and writer -> reader round-trips. Reading with the other setting is wrong by
// far more than the tolerance (the two conventions are told apart).
TEST(Conversions, OdometryTwistFrameRoundTrip) {
  const double roll = 0.35, pitch = -0.5, yaw = 2.4;
  const Eigen::Vector3d v_world(1.2, -0.7, 0.4), w_body(0.5, -0.6, 0.9);
  Vector12 x;
  x << 1, 2, 3, v_world, roll, pitch, yaw, w_body;
  const Eigen::Matrix3d R = handRotation(roll, pitch, yaw);
  for (TwistFrame frame : {TwistFrame::kChild, TwistFrame::kWorld}) {
    SCOPED_TRACE(toString(frame));
    const bool child = frame == TwistFrame::kChild;
    const Eigen::Vector3d linear = child ? Eigen::Vector3d(R.transpose() * v_world) : v_world;
    const Eigen::Vector3d angular = child ? w_body : Eigen::Vector3d(R * w_body);

    nav_msgs::Odometry written;
    odometryFromState(x, frame, written);
    EXPECT_LT((linearOf(written) - linear).norm(), 1e-12);
    EXPECT_LT((angularOf(written) - angular).norm(), 1e-12);
    const auto& q = written.pose.pose.orientation;
    const geometry_msgs::Quaternion h = handQuaternion(roll, pitch, yaw);
    EXPECT_LT(std::abs(q.w - h.w) + std::abs(q.x - h.x) + std::abs(q.y - h.y) + std::abs(q.z - h.z),
              1e-12);

    nav_msgs::Odometry by_hand;
    by_hand.pose.pose.position.x = 1;
    by_hand.pose.pose.position.y = 2;
    by_hand.pose.pose.position.z = 3;
    by_hand.pose.pose.orientation = h;
    by_hand.twist.twist.linear.x = linear(0);
    by_hand.twist.twist.linear.y = linear(1);
    by_hand.twist.twist.linear.z = linear(2);
    by_hand.twist.twist.angular.x = angular(0);
    by_hand.twist.twist.angular.y = angular(1);
    by_hand.twist.twist.angular.z = angular(2);
    Vector12 y = Vector12::Zero();
    ASSERT_EQ(stateFromOdometry(by_hand, frame, y), OdometryCheck::kOk);
    EXPECT_LT((y - x).norm(), 1e-12) << y.transpose();

    y.setZero();
    ASSERT_EQ(stateFromOdometry(written, frame, y), OdometryCheck::kOk);
    EXPECT_LT((y - x).norm(), 1e-12) << y.transpose();

    const TwistFrame other = child ? TwistFrame::kWorld : TwistFrame::kChild;
    ASSERT_EQ(stateFromOdometry(written, other, y), OdometryCheck::kOk);
    EXPECT_GT((y.segment<3>(kVx) - v_world).norm(), 0.5);
    EXPECT_GT((y.segment<3>(kWx) - w_body).norm(), 0.5);
  }
}

TEST(Conversions, TwistFrameNames) {
  TwistFrame f = TwistFrame::kWorld;
  ASSERT_TRUE(parseTwistFrame("child", f));
  EXPECT_EQ(f, TwistFrame::kChild);
  EXPECT_STREQ(toString(f), "child");
  ASSERT_TRUE(parseTwistFrame("world", f));
  EXPECT_EQ(f, TwistFrame::kWorld);
  EXPECT_STREQ(toString(f), "world");
  for (const char* bad : {"", "body", "Child", "base_link", "world "})
    EXPECT_FALSE(parseTwistFrame(bad, f)) << bad;
  EXPECT_EQ(f, TwistFrame::kWorld);  // untouched
}

TEST(Conversions, OdometryRefusesGarbage) {
  Vector12 x = Vector12::Constant(7.0), y = x;
  nav_msgs::Odometry msg;
  msg.pose.pose.orientation.w = 1.0;
  msg.pose.pose.position.z = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(stateFromOdometry(msg, TwistFrame::kChild, y), OdometryCheck::kNonFinite);
  msg.pose.pose.position.z = 0.0;
  msg.twist.twist.angular.y = std::numeric_limits<double>::infinity();
  EXPECT_EQ(stateFromOdometry(msg, TwistFrame::kChild, y), OdometryCheck::kNonFinite);
  msg.twist.twist.angular.y = 0.0;
  msg.pose.pose.orientation.w = 0.0;  // zero quaternion
  EXPECT_EQ(stateFromOdometry(msg, TwistFrame::kChild, y), OdometryCheck::kBadQuaternion);
  msg.pose.pose.orientation.w = 1.02;  // 2 % off: a bug upstream, not rounding
  EXPECT_EQ(stateFromOdometry(msg, TwistFrame::kChild, y), OdometryCheck::kBadQuaternion);
  EXPECT_EQ(x, y);                      // untouched
  msg.pose.pose.orientation.w = 1.005;  // within kQuaternionNormTolerance: normalised
  EXPECT_EQ(stateFromOdometry(msg, TwistFrame::kChild, y), OdometryCheck::kOk);
  EXPECT_EQ(y(kRoll), 0.0);
}

// One good message, then each bad class (README "Bad input and safe behaviour") against
// it; the state and the last accepted stamp are written for accepted messages only.
TEST(InputChecks, OdometryFrameAndStampClasses) {
  nav_msgs::Odometry msg;
  msg.header.frame_id = "world";
  msg.pose.pose.orientation.w = 1.0;
  msg.pose.pose.position.z = 2.0;
  const double timeout = 0.1;
  const OdometryConvention world;  // "world", "base_link", twist in the child frame
  double last = -std::numeric_limits<double>::infinity();
  Vector12 x = Vector12::Constant(7.0);
  msg.header.stamp = ros::Time(100.0);
  ASSERT_EQ(checkOdometry(msg, world, 100.05, timeout, &last, x), OdometryCheck::kOk);
  EXPECT_EQ(last, 100.0);
  EXPECT_EQ(x(kPz), 2.0);

  const Vector12 good = x;
  msg.pose.pose.position.z = 3.0;       // a refused message must not move the state
  msg.header.stamp = ros::Time(99.99);  // within the timeout but before the last one
  EXPECT_EQ(checkOdometry(msg, world, 100.06, timeout, &last, x), OdometryCheck::kTimeBackwards);
  msg.header.stamp = ros::Time(99.9);  // 0.2 s old
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kStale);
  msg.header.stamp = ros::Time(100.5);  // 0.4 s ahead
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kFutureStamp);
  msg.header.stamp = ros::Time(100.1);
  msg.header.frame_id = "odom";
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kWrongFrame);
  msg.header.frame_id = "world";
  msg.child_frame_id = "camera_link";  // another body's pose
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kWrongChildFrame);
  msg.child_frame_id = "base_link2";
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kWrongChildFrame);
  msg.child_frame_id = "base_link";
  msg.pose.pose.orientation.x = 0.5;  // |q| = 1.118
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kBadQuaternion);
  msg.pose.pose.orientation.x = 0.0;
  msg.twist.twist.linear.x = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kNonFinite);
  EXPECT_EQ(x, good);
  EXPECT_EQ(last, 100.0);

  msg.twist.twist.linear.x = 0.0;
  msg.header.frame_id = "/world";  // tf1 style: the same frame
  msg.child_frame_id = "/base_link";
  ASSERT_EQ(checkOdometry(msg, world, 100.1, timeout, &last, x), OdometryCheck::kOk);
  EXPECT_EQ(x(kPz), 3.0);
  EXPECT_EQ(last, 100.1);
  msg.header.stamp = ros::Time(0);  // unstamped: taken as "now", and now >= last
  msg.header.frame_id = "";
  msg.child_frame_id = "";
  EXPECT_EQ(checkOdometry(msg, world, 100.2, timeout, &last, x), OdometryCheck::kOk);
  EXPECT_EQ(last, 100.2);
  // The clock restarts (simulator relaunched, use_sim_time): stamps near the new "now" are
  // accepted again instead of being "backwards" forever.
  msg.header.stamp = ros::Time(3.0);
  EXPECT_EQ(checkOdometry(msg, world, 3.01, timeout, &last, x), OdometryCheck::kOk);
  EXPECT_EQ(last, 3.0);
  for (int c = 0; c < static_cast<int>(OdometryCheck::kCount); ++c)
    EXPECT_STRNE(toString(static_cast<OdometryCheck>(c)), "unknown");
}

// checkOdometry applies the configured body frame and twist frame: a vehicle yawed by +90
// deg with a twist of (0, -1, 0) moves along world +x when the twist is in the child frame,
// along world -y when it is in the world frame.
TEST(InputChecks, OdometryConventionIsApplied) {
  nav_msgs::Odometry msg;
  msg.child_frame_id = "fcu";
  msg.pose.pose.orientation.w = std::sqrt(0.5);
  msg.pose.pose.orientation.z = std::sqrt(0.5);
  msg.twist.twist.linear.y = -1.0;
  OdometryConvention c;
  double last = -std::numeric_limits<double>::infinity();
  Vector12 x = Vector12::Zero();
  EXPECT_EQ(checkOdometry(msg, c, 1.0, 0.1, &last, x), OdometryCheck::kWrongChildFrame);
  c.body_frame = "fcu";
  ASSERT_EQ(checkOdometry(msg, c, 1.0, 0.1, &last, x), OdometryCheck::kOk);
  EXPECT_NEAR(x(kVx), 1.0, 1e-12);
  EXPECT_NEAR(x(kVy), 0.0, 1e-12);
  c.twist_frame = TwistFrame::kWorld;
  ASSERT_EQ(checkOdometry(msg, c, 1.1, 0.1, &last, x), OdometryCheck::kOk);
  EXPECT_NEAR(x(kVx), 0.0, 1e-12);
  EXPECT_NEAR(x(kVy), -1.0, 1e-12);
}

TEST(InputChecks, FrameNames) {
  EXPECT_TRUE(isWorldFrame("", "world"));
  EXPECT_TRUE(isWorldFrame("world", "world"));
  EXPECT_TRUE(isWorldFrame("/world", "world"));
  EXPECT_TRUE(isWorldFrame("world", "/world"));
  EXPECT_FALSE(isWorldFrame("worl", "world"));
  EXPECT_FALSE(isWorldFrame("world2", "world"));
  EXPECT_FALSE(isWorldFrame("map", "world"));
  EXPECT_FALSE(isWorldFrame("/", "world"));
  EXPECT_TRUE(isBodyFrame("", "base_link"));
  EXPECT_TRUE(isBodyFrame("/base_link", "base_link"));
  EXPECT_FALSE(isBodyFrame("base_link_frd", "base_link"));
  EXPECT_FALSE(isBodyFrame("world", "base_link"));
}

trajectory_msgs::MultiDOFJointTrajectory ramp(double stamp_s, int n, double speed_mps) {
  trajectory_msgs::MultiDOFJointTrajectory msg;
  msg.header.stamp = ros::Time(stamp_s);
  msg.header.frame_id = "world";
  msg.points.resize(n);
  for (int k = 0; k < n; ++k)
    trajectoryPoint(Eigen::Vector3d(speed_mps * 0.02 * k, 0, 1), Eigen::Vector3d(speed_mps, 0, 0),
                    0.0, 0.02 * k, msg.points[k]);
  return msg;
}

TEST(InputChecks, ReferenceClasses) {
  ReferenceSamples out, untouched;
  out.count = untouched.count = 3;  // a marker: refused messages leave it
  auto msg = ramp(10.0, 5, 1.0);
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kOk);
  EXPECT_EQ(out.count, 5);
  out.count = 3;

  msg.header.frame_id = "base_link";
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kWrongFrame);
  msg.header.frame_id = "world";
  msg.points[2].time_from_start = ros::Duration(0.001);
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kTimesNotIncreasing);
  msg = ramp(10.0, 5, 1.0);
  msg.points[4].transforms[0].translation.z = 2e6;
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kOutOfRange);
  msg = ramp(10.0, 5, 1.0);
  msg.points[1].velocities[0].linear.y = -150.0;
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kOutOfRange);
  msg.points[1].velocities[0].linear.y = std::numeric_limits<double>::infinity();
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kNonFinite);
  msg = ramp(10.0, 5, 1.0);
  msg.points[3].transforms.clear();
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", out), ReferenceCheck::kEmpty);
  EXPECT_EQ(out.count, 3);

  geometry_msgs::PoseStamped pose;
  pose.header.frame_id = "map";
  pose.pose.orientation.w = 1.0;
  EXPECT_EQ(referenceFromPose(pose, 5.0, "world", out), ReferenceCheck::kWrongFrame);
  pose.header.frame_id = "";
  pose.pose.position.x = -1e7;
  EXPECT_EQ(referenceFromPose(pose, 5.0, "world", out), ReferenceCheck::kOutOfRange);
  pose.pose.position.x = std::nan("");
  EXPECT_EQ(referenceFromPose(pose, 5.0, "world", out), ReferenceCheck::kNonFinite);
  EXPECT_EQ(out.count, 3);
  pose.pose.position.x = 1.0;
  ASSERT_EQ(referenceFromPose(pose, 5.0, "world", out), ReferenceCheck::kOk);
  EXPECT_EQ(out.time_s[0], 5.0);  // unstamped: the receipt time
  for (int c = 0; c < static_cast<int>(ReferenceCheck::kCount); ++c)
    EXPECT_STRNE(toString(static_cast<ReferenceCheck>(c)), "unknown");
}

// Jumps: against the position in effect now, and between consecutive samples; distances are
// computed by hand here (ground truth), not by the code under test.
TEST(InputChecks, ReferenceJumps) {
  ReferenceSamples ref;
  ASSERT_EQ(referenceFromTrajectory(ramp(10.0, 11, 2.0), 0.0, "world", ref), ReferenceCheck::kOk);
  // Samples (0.04 k, 0, 1) at t = 10 + 0.02 k. At t = 10.05 the reference is at x = 0.1.
  EXPECT_NEAR(ref.sample(10.05).position_m.x(), 0.1, 1e-12);
  EXPECT_NEAR(ref.sample(0.0).position_m.x(), 0.0, 1e-12);   // before: first sample
  EXPECT_NEAR(ref.sample(99.0).position_m.x(), 0.4, 1e-12);  // after: last sample
  double jump = -1.0;
  const Eigen::Vector3d here(0.1, 0.0, 1.0);
  EXPECT_EQ(checkReferenceJumps(ref, 10.05, here, 0.5, &jump), ReferenceCheck::kOk);
  EXPECT_NEAR(jump, 0.04, 1e-12);  // largest step: consecutive samples
  // Current position 3 m (x) and 4 m (z) away: 5 m.
  const Eigen::Vector3d far(0.1 + 3.0, 0.0, 1.0 + 4.0);
  EXPECT_EQ(checkReferenceJumps(ref, 10.05, far, 5.1, &jump), ReferenceCheck::kOk);
  EXPECT_NEAR(jump, 5.0, 1e-9);
  EXPECT_EQ(checkReferenceJumps(ref, 10.05, far, 4.9, &jump), ReferenceCheck::kJump);
  // A step inside the trajectory.
  ref.position_m[6].y() += 2.0;
  EXPECT_EQ(checkReferenceJumps(ref, 10.05, here, 1.9, &jump), ReferenceCheck::kJump);
  EXPECT_NEAR(jump, std::sqrt(0.04 * 0.04 + 4.0), 1e-9);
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
  ASSERT_EQ(referenceFromPose(pose, 0.0, "world", ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12 * 10);
  sampleHorizon(ref, 100.0, 0.02, refs);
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
  ASSERT_EQ(referenceFromTrajectory(msg, 0.0, "world", ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12 * 10);
  const double t = 50.013;  // 13 ms after the stamp: between the samples
  sampleHorizon(ref, t, 0.02, refs);
  for (int k = 1; k <= 9; ++k) {  // inside the samples: exact on a ramp
    EXPECT_NEAR(refs(12 * (k - 1) + kPx), t + 0.02 * k, 1e-9) << k;
    EXPECT_NEAR(refs(12 * (k - 1) + kVx), 1.0, 1e-12);
    EXPECT_NEAR(refs(12 * (k - 1) + kYaw), 3.1, 1e-9);
  }
  EXPECT_NEAR(refs(12 * 9 + kPx), 50.2, 1e-9);  // past the last sample: clamped

  msg.points[3].transforms[0].translation.y = std::nan("");
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", ref), ReferenceCheck::kNonFinite);
  msg.points.clear();
  EXPECT_EQ(referenceFromTrajectory(msg, 0.0, "world", ref), ReferenceCheck::kEmpty);
}

TEST(Conversions, YawIsUnwrappedBetweenSamples) {
  trajectory_msgs::MultiDOFJointTrajectory msg;
  msg.header.stamp = ros::Time(1.0);
  msg.points.resize(2);
  trajectoryPoint(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 3.0, 0.0, msg.points[0]);
  trajectoryPoint(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), -3.0, 1.0, msg.points[1]);
  ReferenceSamples ref;
  ASSERT_EQ(referenceFromTrajectory(msg, 0.0, "world", ref), ReferenceCheck::kOk);
  Eigen::VectorXd refs(12);
  sampleHorizon(ref, 1.5 - 0.02, 0.02, refs);  // halfway: through pi, not through 0
  EXPECT_NEAR(std::abs(refs(kYaw)), M_PI, 1e-9);
}

}  // namespace
}  // namespace npe

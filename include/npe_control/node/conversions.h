/// @file conversions.h
/// Message <-> state conversions of the ROS layer. Nothing algorithmic: the nodes convert
/// with these and call the core and sim libraries.
///
/// Conventions (state x = [p v xi w], MATH.md "Model"):
/// - nav_msgs/Odometry: pose.pose = body pose in the world frame (header.frame_id, "world");
///   twist.twist.linear = velocity of the body origin in the WORLD frame (not the child
///   frame as REP 105 would have it; this is what quadrotor_sim publishes);
///   twist.twist.angular = angular velocity in the WORLD frame as well, so that the whole
///   twist is in one frame. The state's body rates are w_B = R' w_W with R = R(xi) the body
///   -> world rotation; odometryFromState() applies the inverse.
/// - Euler angles: ZYX, R = Rz(yaw) Ry(pitch) Rx(roll); yaw in (-pi, pi], pitch in
///   [-pi/2, pi/2].
/// - geometry_msgs/Wrench: body frame ("base_link"), force.z = total thrust F [N] along body
///   +z, torque = body moments [N m]; force.x, force.y are 0.
/// - trajectory_msgs/MultiDOFJointTrajectory: points[k] holds the reference at
///   header.stamp + points[k].time_from_start (the player sends r1..rN at t + k dt,
///   k = 1..N); transforms[0] = position and yaw, velocities[0].linear = velocity (world,
///   optional: 0 if absent). A single point is a setpoint.
#pragma once

#include "npe_control/core/model.h"

#include <geometry_msgs/PoseStamped.h>
#include <geometry_msgs/WrenchStamped.h>
#include <nav_msgs/Odometry.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>

namespace npe {

/// ZYX Euler angles [roll, pitch, yaw] of a unit quaternion (normalised first).
Eigen::Vector3d eulerZyxFromQuaternion(const Eigen::Quaterniond& q);
/// Quaternion of R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Quaterniond quaternionFromEulerZyx(double roll, double pitch, double yaw);
/// Yaw of a quaternion (ZYX).
double yawFromQuaternion(const Eigen::Quaterniond& q);

/// Why an odometry message was refused.
enum class OdometryCheck { kOk, kNonFinite, kBadQuaternion };
const char* toString(OdometryCheck check);

/// Odometry -> state (see the file comment for frames). Refuses non-finite entries and
/// quaternions whose norm is not within [0.5, 1.5] (it is normalised otherwise). x is only
/// written when the result is kOk. No allocation.
OdometryCheck stateFromOdometry(const nav_msgs::Odometry& msg, Vector12& x);

/// State -> odometry (pose and twist; header and frame ids are left to the caller).
void odometryFromState(const Vector12& x, nav_msgs::Odometry& msg);

/// Input u = [F tau_x tau_y tau_z] -> wrench (body frame). No allocation.
void wrenchFromInput(const Vector4& u, geometry_msgs::Wrench& msg);
/// Wrench -> input; false (u untouched) if an entry is non-finite.
bool inputFromWrench(const geometry_msgs::Wrench& msg, Vector4& u);

/// A reference as received: up to kMaxPoints samples at absolute times. Plain fixed-size
/// data, so copying it never allocates (it travels through a RealtimeBuffer).
struct ReferenceSamples {
  static constexpr int kMaxPoints = 64;
  int count = 0;                          ///< 0 = no reference yet
  std::array<double, kMaxPoints> time_s;  ///< absolute times [s] (ROS time), non-decreasing
  std::array<Eigen::Vector3d, kMaxPoints> position_m;
  std::array<Eigen::Vector3d, kMaxPoints> velocity_mps;
  std::array<double, kMaxPoints> yaw_rad;  ///< unwrapped along the samples
};

/// Why a reference message was refused.
enum class ReferenceCheck { kOk, kEmpty, kNonFinite, kTimesNotIncreasing };
const char* toString(ReferenceCheck check);

/// Trajectory -> samples. `receipt_time_s` replaces a zero header stamp. At most
/// kMaxPoints points are used (the rest are ignored). out is only written when kOk.
ReferenceCheck referenceFromTrajectory(const trajectory_msgs::MultiDOFJointTrajectory& msg,
                                       double receipt_time_s, ReferenceSamples& out);
/// A pose setpoint -> a one-sample reference (zero velocity, yaw of the orientation).
ReferenceCheck referenceFromPose(const geometry_msgs::PoseStamped& msg, ReferenceSamples& out);

/// Fills refs (12 n) with r_k at times t_s + k dt_s, k = 1..n: position and yaw linearly
/// interpolated between samples (clamped at both ends, so a single sample is a setpoint),
/// velocity of the segment's samples interpolated likewise; roll, pitch and rates 0. Yaw
/// wrapped to (-pi, pi]. Real-time safe: no allocation (refs must have 12 n entries).
void sampleReference(const ReferenceSamples& ref, double t_s, double dt_s, int n,
                     Eigen::Ref<Eigen::VectorXd> refs);

/// One reference point (position, velocity, yaw) -> trajectory point at time_from_start_s.
void trajectoryPoint(const Eigen::Vector3d& position_m, const Eigen::Vector3d& velocity_mps,
                     double yaw_rad, double time_from_start_s,
                     trajectory_msgs::MultiDOFJointTrajectoryPoint& point);

}  // namespace npe

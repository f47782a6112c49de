/// @file conversions.h
/// Message <-> state conversions of the ROS layer. Nothing algorithmic: the nodes convert
/// with these and call the core and sim libraries.
///
/// Conventions (state x = [p v xi w], doc/formulation.md "Model"):
/// - nav_msgs/Odometry, as the message defines it (and mavros, robot_localization, RotorS
///   publish it): pose.pose = body pose in header.frame_id (the world frame); the twist in
///   child_frame_id (the body frame): twist.twist.linear = R' v_W, the velocity of the body
///   origin in body axes, and twist.twist.angular = w_B, the body rates, with R = R(xi) the
///   body -> world rotation of the message's own orientation. The reader rotates the
///   velocity into the world frame (v_W = R v_B); the angular velocity already is the
///   state's body rate. TwistFrame::kWorld reads and writes an estimator that publishes
///   its whole twist in the world frame instead (linear = v_W, angular = R w_B).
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
#include "npe_control/core/reference.h"

#include <geometry_msgs/PoseStamped.h>
#include <geometry_msgs/WrenchStamped.h>
#include <nav_msgs/Odometry.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <string>

namespace npe {

/// ZYX Euler angles [roll, pitch, yaw] of a unit quaternion (normalised first).
Eigen::Vector3d eulerZyxFromQuaternion(const Eigen::Quaterniond& q);
/// Quaternion of R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Quaterniond quaternionFromEulerZyx(double roll, double pitch, double yaw);
/// Yaw of a quaternion (ZYX).
double yawFromQuaternion(const Eigen::Quaterniond& q);

/// Frame of an odometry message's twist (linear and angular alike; see the file comment).
enum class TwistFrame {
  kChild,  ///< child_frame_id, the body frame: what nav_msgs/Odometry defines (default)
  kWorld   ///< header.frame_id, the world frame: estimators that do not follow the message
};
/// "child" / "world" (the values of the node parameter odometry_twist_frame).
const char* toString(TwistFrame frame);
/// "child" or "world" -> frame; false (frame untouched) for anything else.
bool parseTwistFrame(const std::string& name, TwistFrame& frame);

/// Why an odometry message was refused (kCount = number of reasons, for counters).
enum class OdometryCheck {
  kOk,
  kNonFinite,        ///< a NaN or infinite entry
  kBadQuaternion,    ///< | |q| - 1 | > kQuaternionNormTolerance
  kWrongFrame,       ///< header.frame_id is neither empty nor the world frame
  kWrongChildFrame,  ///< child_frame_id is neither empty nor the body frame
  kStale,            ///< stamped more than the timeout before now
  kFutureStamp,      ///< stamped more than the timeout after now (clocks not synchronised)
  kTimeBackwards,    ///< stamped before the last accepted message
  kCount
};
const char* toString(OdometryCheck check);

/// Accepted deviation of an orientation quaternion's norm from 1 (it is normalised after).
constexpr double kQuaternionNormTolerance = 1e-2;

/// Odometry -> state, the twist read in `twist_frame` (see the file comment). Refuses
/// non-finite entries and quaternions whose norm is off by more than
/// kQuaternionNormTolerance. x is only written when the result is kOk. Checks the content
/// only (see checkOdometry). No allocation.
OdometryCheck stateFromOdometry(const nav_msgs::Odometry& msg, TwistFrame twist_frame, Vector12& x);

/// "" and `world_frame` are the world frame; a leading '/' (tf1 style) is ignored on both.
bool isWorldFrame(const std::string& frame_id, const std::string& world_frame);
/// The same test for a child_frame_id against the body frame ("" is the body frame).
bool isBodyFrame(const std::string& child_frame_id, const std::string& body_frame);

/// What the controller expects of odometry: the frames its pose relates (header.frame_id,
/// child_frame_id; "" is accepted for either) and the frame its twist is in.
struct OdometryConvention {
  std::string world_frame = "world";
  std::string body_frame = "base_link";
  TwistFrame twist_frame = TwistFrame::kChild;
};

/// Everything about one odometry message received at ROS time now_s: its content
/// (stateFromOdometry in convention.twist_frame), its frames (header.frame_id, then
/// child_frame_id), and, when it is stamped (a zero stamp means "now"), that the stamp is
/// within timeout_s of now_s and not before *last_stamp_s (the last accepted stamp, -inf at
/// start). When ROS time itself went back (now_s + timeout_s before *last_stamp_s: a
/// restarted simulator or bag under use_sim_time) the last stamp is forgotten. On kOk
/// writes x and *last_stamp_s. No allocation.
OdometryCheck checkOdometry(const nav_msgs::Odometry& msg, const OdometryConvention& convention,
                            double now_s, double timeout_s, double* last_stamp_s, Vector12& x);

/// State -> odometry: pose, and the twist in `twist_frame` (the simulator publishes
/// kChild); header and frame ids are left to the caller. No allocation.
void odometryFromState(const Vector12& x, TwistFrame twist_frame, nav_msgs::Odometry& msg);

/// Input u = [F tau_x tau_y tau_z] -> wrench (body frame). No allocation.
void wrenchFromInput(const Vector4& u, geometry_msgs::Wrench& msg);
/// Wrench -> input; false (u untouched) if an entry is non-finite.
bool inputFromWrench(const geometry_msgs::Wrench& msg, Vector4& u);

/// Why a reference message was refused (kCount = number of reasons, for counters).
enum class ReferenceCheck {
  kOk,
  kEmpty,               ///< no points, or a point without transforms
  kNonFinite,           ///< a NaN or infinite entry
  kOutOfRange,          ///< |position| > kMaxReferencePosition or |velocity| > kMaxReferenceSpeed
  kTimesNotIncreasing,  ///< time_from_start decreases along the points
  kWrongFrame,          ///< header.frame_id is neither empty nor the world frame
  kJump,                ///< a step larger than the allowed jump (see checkReferenceJumps)
  kCount
};
const char* toString(ReferenceCheck check);

constexpr double kMaxReferencePosition = 1e6;  ///< [m] per axis
constexpr double kMaxReferenceSpeed = 100.0;   ///< [m/s] per axis

/// Trajectory -> samples. `receipt_time_s` replaces a zero header stamp. At most
/// kMaxPoints points are used (the rest are ignored). Checks content and frame. out is
/// only written when kOk.
ReferenceCheck referenceFromTrajectory(const trajectory_msgs::MultiDOFJointTrajectory& msg,
                                       double receipt_time_s, const std::string& world_frame,
                                       ReferenceSamples& out);
/// A pose setpoint -> a one-sample reference (zero velocity, yaw of the orientation).
/// `receipt_time_s` replaces a zero header stamp.
ReferenceCheck referenceFromPose(const geometry_msgs::PoseStamped& msg, double receipt_time_s,
                                 const std::string& world_frame, ReferenceSamples& out);

/// Jump check of a new reference: no two consecutive samples more than max_jump_m apart,
/// and its position at now_s no more than max_jump_m from `current_m` (the position the
/// reference in effect asks for now, or the vehicle's position when there is none yet).
/// *jump_m (optional) gets the largest step found. kOk or kJump.
ReferenceCheck checkReferenceJumps(const ReferenceSamples& ref, double now_s,
                                   const Eigen::Vector3d& current_m, double max_jump_m,
                                   double* jump_m = nullptr);

/// One reference point (position, velocity, yaw) -> trajectory point at time_from_start_s.
void trajectoryPoint(const Eigen::Vector3d& position_m, const Eigen::Vector3d& velocity_mps,
                     double yaw_rad, double time_from_start_s,
                     trajectory_msgs::MultiDOFJointTrajectoryPoint& point);

}  // namespace npe

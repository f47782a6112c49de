#include "npe_control/node/conversions.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace npe {
namespace {

bool finite3(double a, double b, double c) {
  return std::isfinite(a) && std::isfinite(b) && std::isfinite(c);
}

// "" is `frame`; a leading '/' (tf1 style) is ignored on both.
bool sameFrame(const std::string& frame_id, const std::string& frame) {
  if (frame_id.empty()) return true;
  const std::size_t a = frame_id[0] == '/' ? 1 : 0;
  const std::size_t b = !frame.empty() && frame[0] == '/' ? 1 : 0;
  return frame_id.compare(a, std::string::npos, frame, b, std::string::npos) == 0;
}

}  // namespace

Eigen::Vector3d eulerZyxFromQuaternion(const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d R = q.normalized().toRotationMatrix();
  // R = Rz(yaw) Ry(pitch) Rx(roll): R(2,0) = -sin(pitch), R(2,1) / R(2,2) = tan(roll),
  // R(1,0) / R(0,0) = tan(yaw).
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return Eigen::Vector3d(roll, pitch, wrapAngle(yaw));
}

Eigen::Quaterniond quaternionFromEulerZyx(double roll, double pitch, double yaw) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()));
}

double yawFromQuaternion(const Eigen::Quaterniond& q) { return eulerZyxFromQuaternion(q)(2); }

const char* toString(TwistFrame frame) { return frame == TwistFrame::kWorld ? "world" : "child"; }

bool parseTwistFrame(const std::string& name, TwistFrame& frame) {
  if (name == "child") {
    frame = TwistFrame::kChild;
  } else if (name == "world") {
    frame = TwistFrame::kWorld;
  } else {
    return false;
  }
  return true;
}

const char* toString(OdometryCheck check) {
  switch (check) {
    case OdometryCheck::kOk:
      return "ok";
    case OdometryCheck::kNonFinite:
      return "non-finite entry";
    case OdometryCheck::kBadQuaternion:
      return "orientation is not a unit quaternion";
    case OdometryCheck::kWrongFrame:
      return "header.frame_id is not the world frame";
    case OdometryCheck::kWrongChildFrame:
      return "child_frame_id is not the body frame";
    case OdometryCheck::kStale:
      return "stale: stamped longer than odometry_timeout ago";
    case OdometryCheck::kFutureStamp:
      return "stamped in the future by more than odometry_timeout (clocks not synchronised?)";
    case OdometryCheck::kTimeBackwards:
      return "stamp went backwards (older than the last accepted odometry)";
    case OdometryCheck::kCount:
      break;
  }
  return "unknown";
}

OdometryCheck stateFromOdometry(const nav_msgs::Odometry& msg, TwistFrame twist_frame,
                                Vector12& x) {
  const auto& p = msg.pose.pose.position;
  const auto& o = msg.pose.pose.orientation;
  const auto& v = msg.twist.twist.linear;
  const auto& w = msg.twist.twist.angular;
  if (!finite3(p.x, p.y, p.z) || !finite3(o.x, o.y, o.z) || !std::isfinite(o.w) ||
      !finite3(v.x, v.y, v.z) || !finite3(w.x, w.y, w.z))
    return OdometryCheck::kNonFinite;
  const Eigen::Quaterniond q(o.w, o.x, o.y, o.z);
  if (!(std::abs(q.norm() - 1.0) <= kQuaternionNormTolerance)) return OdometryCheck::kBadQuaternion;
  const Eigen::Quaterniond qn = q.normalized();
  const Eigen::Vector3d xi = eulerZyxFromQuaternion(qn);
  const Eigen::Matrix3d R = qn.toRotationMatrix();  // body -> world
  const Eigen::Vector3d linear(v.x, v.y, v.z), angular(w.x, w.y, w.z);
  const bool child = twist_frame == TwistFrame::kChild;
  const Eigen::Vector3d v_world = child ? Eigen::Vector3d(R * linear) : linear;
  const Eigen::Vector3d w_body = child ? angular : Eigen::Vector3d(R.transpose() * angular);
  x << p.x, p.y, p.z, v_world(0), v_world(1), v_world(2), xi(0), xi(1), xi(2), w_body(0), w_body(1),
      w_body(2);
  return OdometryCheck::kOk;
}

bool isWorldFrame(const std::string& frame_id, const std::string& world_frame) {
  return sameFrame(frame_id, world_frame);
}

bool isBodyFrame(const std::string& child_frame_id, const std::string& body_frame) {
  return sameFrame(child_frame_id, body_frame);
}

OdometryCheck checkOdometry(const nav_msgs::Odometry& msg, const OdometryConvention& convention,
                            double now_s, double timeout_s, double* last_stamp_s, Vector12& x) {
  Vector12 candidate;
  const OdometryCheck content = stateFromOdometry(msg, convention.twist_frame, candidate);
  if (content != OdometryCheck::kOk) return content;
  if (!isWorldFrame(msg.header.frame_id, convention.world_frame)) return OdometryCheck::kWrongFrame;
  // The pose (and, by default, the twist) is that of child_frame_id: another body's (a
  // camera, an IMU mounted off the centre) would be flown as if it were the vehicle's.
  if (!isBodyFrame(msg.child_frame_id, convention.body_frame))
    return OdometryCheck::kWrongChildFrame;
  const double stamp = msg.header.stamp.isZero() ? now_s : msg.header.stamp.toSec();
  const double age = now_s - stamp;
  if (age > timeout_s) return OdometryCheck::kStale;
  if (age < -timeout_s) return OdometryCheck::kFutureStamp;
  // ROS time itself went back (a restarted simulator or bag under use_sim_time): the old
  // last stamp lies in the future and would refuse everything from now on; start over.
  if (*last_stamp_s > now_s + timeout_s) *last_stamp_s = -std::numeric_limits<double>::infinity();
  if (stamp < *last_stamp_s) return OdometryCheck::kTimeBackwards;
  *last_stamp_s = stamp;
  x = candidate;
  return OdometryCheck::kOk;
}

void odometryFromState(const Vector12& x, TwistFrame twist_frame, nav_msgs::Odometry& msg) {
  const Eigen::Quaterniond q = quaternionFromEulerZyx(x(kRoll), x(kPitch), x(kYaw));
  const Eigen::Matrix3d R = q.toRotationMatrix();  // body -> world
  const bool child = twist_frame == TwistFrame::kChild;
  const Eigen::Vector3d linear =
      child ? Eigen::Vector3d(R.transpose() * x.segment<3>(kVx)) : x.segment<3>(kVx);
  const Eigen::Vector3d angular =
      child ? x.segment<3>(kWx) : Eigen::Vector3d(R * x.segment<3>(kWx));
  auto& pose = msg.pose.pose;
  pose.position.x = x(kPx);
  pose.position.y = x(kPy);
  pose.position.z = x(kPz);
  pose.orientation.w = q.w();
  pose.orientation.x = q.x();
  pose.orientation.y = q.y();
  pose.orientation.z = q.z();
  auto& twist = msg.twist.twist;
  twist.linear.x = linear(0);
  twist.linear.y = linear(1);
  twist.linear.z = linear(2);
  twist.angular.x = angular(0);
  twist.angular.y = angular(1);
  twist.angular.z = angular(2);
}

void wrenchFromInput(const Vector4& u, geometry_msgs::Wrench& msg) {
  msg.force.x = 0.0;
  msg.force.y = 0.0;
  msg.force.z = u(0);
  msg.torque.x = u(1);
  msg.torque.y = u(2);
  msg.torque.z = u(3);
}

bool inputFromWrench(const geometry_msgs::Wrench& msg, Vector4& u) {
  if (!finite3(msg.torque.x, msg.torque.y, msg.torque.z) || !std::isfinite(msg.force.z))
    return false;
  u << msg.force.z, msg.torque.x, msg.torque.y, msg.torque.z;
  return true;
}

const char* toString(ReferenceCheck check) {
  switch (check) {
    case ReferenceCheck::kOk:
      return "ok";
    case ReferenceCheck::kEmpty:
      return "no points (or a point without transforms)";
    case ReferenceCheck::kNonFinite:
      return "non-finite entry";
    case ReferenceCheck::kOutOfRange:
      return "position beyond 1e6 m or velocity beyond 100 m/s";
    case ReferenceCheck::kTimesNotIncreasing:
      return "time_from_start decreases along the points";
    case ReferenceCheck::kWrongFrame:
      return "header.frame_id is not the world frame";
    case ReferenceCheck::kJump:
      return "jump larger than max_reference_jump";
    case ReferenceCheck::kCount:
      break;
  }
  return "unknown";
}

namespace {

bool inRange(double x, double y, double z, double limit) {
  return std::abs(x) <= limit && std::abs(y) <= limit && std::abs(z) <= limit;
}

}  // namespace

ReferenceCheck referenceFromTrajectory(const trajectory_msgs::MultiDOFJointTrajectory& msg,
                                       double receipt_time_s, const std::string& world_frame,
                                       ReferenceSamples& out) {
  const int n = std::min<int>(static_cast<int>(msg.points.size()), ReferenceSamples::kMaxPoints);
  if (n == 0) return ReferenceCheck::kEmpty;
  const double stamp = msg.header.stamp.isZero() ? receipt_time_s : msg.header.stamp.toSec();
  // Validate everything first so that `out` is only written for a good message.
  double last_t = -1e300;
  for (int k = 0; k < n; ++k) {
    const auto& pt = msg.points[k];
    if (pt.transforms.empty()) return ReferenceCheck::kEmpty;
    const auto& tr = pt.transforms[0].translation;
    const auto& q = pt.transforms[0].rotation;
    if (!finite3(tr.x, tr.y, tr.z) || !finite3(q.x, q.y, q.z) || !std::isfinite(q.w))
      return ReferenceCheck::kNonFinite;
    if (!inRange(tr.x, tr.y, tr.z, kMaxReferencePosition)) return ReferenceCheck::kOutOfRange;
    if (!pt.velocities.empty()) {
      const auto& v = pt.velocities[0].linear;
      if (!finite3(v.x, v.y, v.z)) return ReferenceCheck::kNonFinite;
      if (!inRange(v.x, v.y, v.z, kMaxReferenceSpeed)) return ReferenceCheck::kOutOfRange;
    }
    const double t = pt.time_from_start.toSec();
    if (t < last_t) return ReferenceCheck::kTimesNotIncreasing;
    last_t = t;
  }
  if (!isWorldFrame(msg.header.frame_id, world_frame)) return ReferenceCheck::kWrongFrame;
  out.count = n;
  out.stamp_s = msg.header.stamp.toSec();
  for (int k = 0; k < n; ++k) {
    const auto& pt = msg.points[k];
    const auto& tr = pt.transforms[0].translation;
    const auto& q = pt.transforms[0].rotation;
    out.time_s[k] = stamp + pt.time_from_start.toSec();
    out.position_m[k] = Eigen::Vector3d(tr.x, tr.y, tr.z);
    out.velocity_mps[k] = Eigen::Vector3d::Zero();
    if (!pt.velocities.empty()) {
      const auto& v = pt.velocities[0].linear;
      out.velocity_mps[k] = Eigen::Vector3d(v.x, v.y, v.z);
    }
    // An all-zero quaternion means "no orientation given": yaw 0.
    const Eigen::Quaterniond qq(q.w, q.x, q.y, q.z);
    double yaw = qq.norm() > 1e-9 ? yawFromQuaternion(qq) : 0.0;
    if (k > 0) yaw = out.yaw_rad[k - 1] + wrapAngle(yaw - out.yaw_rad[k - 1]);  // unwrap
    out.yaw_rad[k] = yaw;
  }
  return ReferenceCheck::kOk;
}

ReferenceCheck referenceFromPose(const geometry_msgs::PoseStamped& msg, double receipt_time_s,
                                 const std::string& world_frame, ReferenceSamples& out) {
  const auto& p = msg.pose.position;
  const auto& q = msg.pose.orientation;
  if (!finite3(p.x, p.y, p.z) || !finite3(q.x, q.y, q.z) || !std::isfinite(q.w))
    return ReferenceCheck::kNonFinite;
  if (!inRange(p.x, p.y, p.z, kMaxReferencePosition)) return ReferenceCheck::kOutOfRange;
  if (!isWorldFrame(msg.header.frame_id, world_frame)) return ReferenceCheck::kWrongFrame;
  const Eigen::Quaterniond qq(q.w, q.x, q.y, q.z);
  out.count = 1;
  out.stamp_s = msg.header.stamp.toSec();
  out.time_s[0] = msg.header.stamp.isZero() ? receipt_time_s : msg.header.stamp.toSec();
  out.position_m[0] = Eigen::Vector3d(p.x, p.y, p.z);
  out.velocity_mps[0] = Eigen::Vector3d::Zero();
  out.yaw_rad[0] = qq.norm() > 1e-9 ? yawFromQuaternion(qq) : 0.0;
  return ReferenceCheck::kOk;
}

ReferenceCheck checkReferenceJumps(const ReferenceSamples& ref, double now_s,
                                   const Eigen::Vector3d& current_m, double max_jump_m,
                                   double* jump_m) {
  double worst = ref.count > 0 ? (ref.sample(now_s).position_m - current_m).norm() : 0.0;
  for (int k = 1; k < ref.count; ++k)
    worst = std::max(worst, (ref.position_m[k] - ref.position_m[k - 1]).norm());
  if (jump_m) *jump_m = worst;
  return worst > max_jump_m ? ReferenceCheck::kJump : ReferenceCheck::kOk;
}

void trajectoryPoint(const Eigen::Vector3d& position_m, const Eigen::Vector3d& velocity_mps,
                     double yaw_rad, double time_from_start_s,
                     trajectory_msgs::MultiDOFJointTrajectoryPoint& point) {
  point.transforms.resize(1);
  point.velocities.resize(1);
  point.accelerations.clear();
  auto& tr = point.transforms[0];
  tr.translation.x = position_m.x();
  tr.translation.y = position_m.y();
  tr.translation.z = position_m.z();
  tr.rotation.w = std::cos(0.5 * yaw_rad);
  tr.rotation.x = 0.0;
  tr.rotation.y = 0.0;
  tr.rotation.z = std::sin(0.5 * yaw_rad);
  auto& v = point.velocities[0];
  v.linear.x = velocity_mps.x();
  v.linear.y = velocity_mps.y();
  v.linear.z = velocity_mps.z();
  v.angular.x = v.angular.y = v.angular.z = 0.0;
  point.time_from_start = ros::Duration(time_from_start_s);
}

}  // namespace npe

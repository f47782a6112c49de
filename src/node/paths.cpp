#include "npe_control/node/paths.h"

#include "npe_control/node/conversions.h"

#include <algorithm>
#include <cmath>

namespace npe {
namespace {

void setPose(const Eigen::Vector3d& p, double roll, double pitch, double yaw,
             geometry_msgs::PoseStamped& pose) {
  pose.pose.position.x = p.x();
  pose.pose.position.y = p.y();
  pose.pose.position.z = p.z();
  const Eigen::Quaterniond q = quaternionFromEulerZyx(roll, pitch, yaw);
  pose.pose.orientation.w = q.w();
  pose.pose.orientation.x = q.x();
  pose.pose.orientation.y = q.y();
  pose.pose.orientation.z = q.z();
}

}  // namespace

PathFeed::PathFeed(const NpeSettings& settings, double control_rate_hz, double path_rate_hz)
    : problem_(settings, settings.model.horizon),
      horizon_(problem_.horizon()),
      // Twice a path period: every timer event finds a copy at most half a period old (at
      // once a period, the two clocks' drift would make some events find none).
      decimation_(std::max(1L, std::lround(control_rate_hz / (2.0 * path_rate_hz)))) {
  rt_.U = Eigen::VectorXd::Zero(kNu * horizon_);
  rt_.refs = Eigen::VectorXd::Zero(kNx * horizon_);
  out_ = std::make_unique<RealtimeToNonRtBuffer<Snapshot>>(rt_);
  nrt_ = rt_;
}

void PathFeed::addTick(const Supervisor& supervisor, const TickResult& tick,
                       const OdometryInput& odometry) {
  if (ticks_++ % decimation_ == 0) pending_ = true;
  if (!pending_ || !odometry.have_good) return;  // no state to start from yet
  rt_.x0 = odometry.x;
  rt_.d = tick.d;
  rt_.refs = supervisor.references();  // same size: no allocation
  // The command in use: the controller's plan, or its command (pd, a safe mode) held.
  const bool planned =
      tick.mode == ControlMode::kControl && supervisor.controller().plannedInputs(rt_.U);
  if (!planned) {  // in the model's thrust: the one sent is divided by the thrust effectiveness
    Vector4 u = tick.u;
    u(0) *= tick.thrust_effectiveness;
    for (int k = 0; k < horizon_; ++k) rt_.U.segment<kNu>(kNu * k) = u;
  }
  if (out_->tryWriteFromRT(rt_)) pending_ = false;  // else again next tick
}

bool PathFeed::build(const std::string& frame, const ros::Time& stamp, nav_msgs::Path& predicted,
                     nav_msgs::Path& reference) {
  if (!out_->readIfNew(nrt_)) return false;
  const double dt = problem_.model().dt();
  predicted.header.frame_id = reference.header.frame_id = frame;
  predicted.header.stamp = reference.header.stamp = stamp;
  predicted.poses.resize(horizon_ + 1);
  reference.poses.resize(horizon_);
  Vector12 x = nrt_.x0;
  for (int k = 0; k <= horizon_; ++k) {
    geometry_msgs::PoseStamped& pose = predicted.poses[k];
    pose.header.frame_id = frame;
    pose.header.stamp = stamp + ros::Duration(k * dt);
    setPose(x.segment<3>(kPx), x(kRoll), x(kPitch), x(kYaw), pose);
    if (k < horizon_) x = problem_.model().step(x, nrt_.U.segment<kNu>(kNu * k), nrt_.d);
  }
  for (int k = 0; k < horizon_; ++k) {
    const auto r = nrt_.refs.segment<kNx>(kNx * k);
    geometry_msgs::PoseStamped& pose = reference.poses[k];
    pose.header.frame_id = frame;
    pose.header.stamp = stamp + ros::Duration((k + 1) * dt);
    setPose(r.segment<3>(kPx), 0.0, 0.0, r(kYaw), pose);
  }
  return true;
}

}  // namespace npe

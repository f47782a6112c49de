#include "npe_control/node/inputs.h"

#include <algorithm>
#include <cstdio>
#include <limits>

namespace npe {

std::uint64_t RefusalCounters::odometryTotal() const {
  std::uint64_t n = 0;
  for (const auto& c : odometry_) n += static_cast<std::uint64_t>(c.load());
  return n;
}

std::uint64_t RefusalCounters::referenceTotal() const {
  std::uint64_t n = 0;
  for (const auto& c : reference_) n += static_cast<std::uint64_t>(c.load());
  return n;
}

InputGate::InputGate(const OdometryConvention& convention, double odometry_timeout_s,
                     double max_reference_jump_m)
    : convention_(convention),
      odometry_timeout_s_(odometry_timeout_s),
      max_reference_jump_m_(max_reference_jump_m),
      last_odometry_stamp_s_(-std::numeric_limits<double>::infinity()) {}

OdometryCheck InputGate::offerOdometry(const nav_msgs::Odometry& msg, double now_s,
                                       SteadyClock::time_point received) {
  std::lock_guard<std::mutex> lock(odometry_mutex_);
  Vector12 x;
  const OdometryCheck check =
      checkOdometry(msg, convention_, now_s, odometry_timeout_s_, &last_odometry_stamp_s_, x);
  OdometryInput& odometry = odometry_cb_.input;
  if (check != OdometryCheck::kOk) {
    refused_.count(check);
    odometry.last_was_bad = true;
  } else {
    odometry.x = x;
    odometry.stamp_s = msg.header.stamp.toSec();
    // Its age on arrival (a zero stamp means "now"; a stamp ahead of the clock counts as 0).
    odometry.delay_s =
        msg.header.stamp.isZero() ? 0.0 : std::max(0.0, now_s - msg.header.stamp.toSec());
    odometry_cb_.good_received = received;
    odometry.have_good = true;
    odometry.last_was_bad = false;
  }
  odometry_.write(odometry_cb_);
  return check;
}

ReferenceCheck InputGate::offerTrajectory(const trajectory_msgs::MultiDOFJointTrajectory& msg,
                                          double now_s, double* jump_m) {
  std::lock_guard<std::mutex> lock(reference_mutex_);
  return acceptReference(referenceFromTrajectory(msg, now_s, convention_.world_frame, candidate_),
                         now_s, jump_m);
}

ReferenceCheck InputGate::offerSetpoint(const geometry_msgs::PoseStamped& msg, double now_s,
                                        double* jump_m) {
  std::lock_guard<std::mutex> lock(reference_mutex_);
  return acceptReference(referenceFromPose(msg, now_s, convention_.world_frame, candidate_), now_s,
                         jump_m);
}

ReferenceCheck InputGate::acceptReference(ReferenceCheck check, double now_s, double* jump_m) {
  if (check == ReferenceCheck::kOk) {
    // Before the first reference the query thread holds the vehicle's first valid pose.
    Eigen::Vector3d current = candidate_.sample(now_s).position_m;
    if (in_effect_.count > 0) {
      current = in_effect_.sample(now_s).position_m;
    } else {
      std::lock_guard<std::mutex> lock(odometry_mutex_);
      if (odometry_cb_.input.have_good) current = odometry_cb_.input.x.segment<3>(kPx);
    }
    check = checkReferenceJumps(candidate_, now_s, current, max_reference_jump_m_, jump_m);
  }
  if (check != ReferenceCheck::kOk) {
    refused_.count(check);
    return check;
  }
  in_effect_ = candidate_;
  reference_.write(in_effect_);
  return check;
}

void InputGate::referenceInEffect(ReferenceSamples& out) {
  std::lock_guard<std::mutex> lock(reference_mutex_);
  out = in_effect_;
}

OdometryInput InputGate::odometry(SteadyClock::time_point t0) {
  const OdometrySample& sample = odometry_.readFromRT();
  OdometryInput input = sample.input;
  input.received_s = std::chrono::duration<double>(sample.good_received - t0).count();
  return input;
}

const ReferenceSamples* InputGate::reference() {
  const ReferenceSamples& received = reference_.readFromRT();
  return received.count > 0 ? &received : nullptr;
}

std::string InputGate::refusal(OdometryCheck check, const nav_msgs::Odometry& msg,
                               double now_s) const {
  char numbers[128];
  std::snprintf(numbers, sizeof(numbers), "stamp %.3f s, now %.3f s, odometry_timeout %.3f s",
                msg.header.stamp.toSec(), now_s, odometry_timeout_s_);
  return std::string("refused odometry: ") + toString(check) + " (frame '" + msg.header.frame_id +
         "', child_frame_id '" + msg.child_frame_id + "', " + numbers + ")";
}

std::string InputGate::refusal(ReferenceCheck check, double jump_m, const char* what,
                               const std::string& frame_id) const {
  char detail[96] = "";
  if (check == ReferenceCheck::kJump)
    std::snprintf(detail, sizeof(detail), " (%.3f m > %.3f m)", jump_m, max_reference_jump_m_);
  return std::string("refused ") + what + ": " + toString(check) + detail + " (frame '" + frame_id +
         "'); holding the last valid reference";
}

}  // namespace npe

/// @file inputs.h
/// npe_controller's inputs on their way from the ROS callbacks to the query thread: every
/// odometry, reference and setpoint message is checked (conversions.h) and, if refused,
/// counted by reason; accepted ones go into RealtimeBuffers that the query thread reads
/// without waiting. What the query thread makes of them (mode, hold, samples) is the
/// Supervisor's (supervisor.h). No ROS master needed (tests feed messages directly).
#pragma once

#include "npe_control/core/reference.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/conversions.h"
#include "npe_control/node/realtime_buffer.h"

#include <geometry_msgs/PoseStamped.h>
#include <nav_msgs/Odometry.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>

namespace npe {

/// Refused input messages by reason: the callbacks count, the query thread reads.
class RefusalCounters {
 public:
  void count(OdometryCheck check) { ++odometry_[static_cast<std::size_t>(check)]; }
  void count(ReferenceCheck check) { ++reference_[static_cast<std::size_t>(check)]; }
  std::uint64_t odometry(OdometryCheck check) const {
    return static_cast<std::uint64_t>(odometry_[static_cast<std::size_t>(check)].load());
  }
  std::uint64_t reference(ReferenceCheck check) const {
    return static_cast<std::uint64_t>(reference_[static_cast<std::size_t>(check)].load());
  }
  std::uint64_t odometryTotal() const;   ///< the sum over the reasons
  std::uint64_t referenceTotal() const;  ///< the sum over the reasons

 private:
  std::array<std::atomic<long>, static_cast<std::size_t>(OdometryCheck::kCount)> odometry_{};
  std::array<std::atomic<long>, static_cast<std::size_t>(ReferenceCheck::kCount)> reference_{};
};

/// Thread rules: the offer*() and referenceInEffect() on callback threads (they lock
/// briefly, the reference's lock before the odometry's); odometry() and reference() on the
/// query thread only (never wait, never allocate).
class InputGate {
 public:
  using SteadyClock = std::chrono::steady_clock;

  /// @param convention frames and twist frame of accepted odometry
  /// @param odometry_timeout_s [s] odometry stamped further from now is refused (stale, or
  ///        from the future)
  /// @param max_reference_jump_m [m] larger steps in a reference are refused
  InputGate(const OdometryConvention& convention, double odometry_timeout_s,
            double max_reference_jump_m);

  /// Odometry received at ROS time now_s [s] and steady time `received` (checkOdometry()).
  /// Refused: counted, the state kept, and the query thread told the newest was bad.
  OdometryCheck offerOdometry(const nav_msgs::Odometry& msg, double now_s,
                              SteadyClock::time_point received);
  /// A trajectory or a setpoint received at ROS time now_s [s]: checked as a message, then
  /// for jumps (checkReferenceJumps()) from what the reference in effect asks for at now_s,
  /// or, before the first reference, from the vehicle's last valid position. Accepted, it is
  /// the reference in effect; refused, the previous one stays. *jump_m gets the largest
  /// step found (when the message itself was fine).
  ReferenceCheck offerTrajectory(const trajectory_msgs::MultiDOFJointTrajectory& msg, double now_s,
                                 double* jump_m);
  ReferenceCheck offerSetpoint(const geometry_msgs::PoseStamped& msg, double now_s, double* jump_m);
  /// A copy of the reference in effect (count 0 before the first).
  void referenceInEffect(ReferenceSamples& out);

  /// The log line of a refused odometry message received at ROS time now_s [s]: "refused
  /// odometry: <why> (frame '.', child_frame_id '.', stamp, now, odometry_timeout)".
  std::string refusal(OdometryCheck check, const nav_msgs::Odometry& msg, double now_s) const;
  /// The log line of a refused reference (`what`: "reference", "setpoint") in frame_id, with
  /// its largest step jump_m [m] if that was the reason.
  std::string refusal(ReferenceCheck check, double jump_m, const char* what,
                      const std::string& frame_id) const;

  /// Query thread: the newest odometry, its arrival time on the clock that is 0 at t0 [s].
  OdometryInput odometry(SteadyClock::time_point t0);
  /// Query thread: the newest accepted reference, nullptr before the first one.
  const ReferenceSamples* reference();

  const RefusalCounters& refused() const { return refused_; }

 private:
  struct OdometrySample {
    OdometryInput input;  // received_s is set by odometry()
    SteadyClock::time_point good_received{};
  };
  ReferenceCheck acceptReference(ReferenceCheck check, double now_s, double* jump_m);

  OdometryConvention convention_;
  double odometry_timeout_s_, max_reference_jump_m_;
  RealtimeBuffer<OdometrySample> odometry_;
  OdometrySample odometry_cb_;  // callback side
  double last_odometry_stamp_s_;
  std::mutex odometry_mutex_;  // guards odometry_cb_, last_odometry_stamp_s_
  RealtimeBuffer<ReferenceSamples> reference_;
  ReferenceSamples in_effect_, candidate_;  // callback side
  std::mutex reference_mutex_;              // guards in_effect_, candidate_
  RefusalCounters refused_;
};

}  // namespace npe

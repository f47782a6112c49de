/// @file status.h
/// npe/status and npe/disturbance of npe_controller (doc/interfaces.md "ControllerStatus"),
/// filled from one Supervisor tick, the refused-message counters (inputs.h) and the query
/// thread's loop timing, and published on threads of their own. Nothing algorithmic; no
/// allocation (the query thread fills them every tick).
#pragma once

#include "npe_control/ControllerStatus.h"
#include "npe_control/core/model.h"
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/realtime_publisher.h"

#include <geometry_msgs/Wrench.h>
#include <geometry_msgs/WrenchStamped.h>
#include <ros/time.h>

#include <functional>
#include <string>

namespace npe {

/// Fills every field of `s` but the header and `controller` (set once at start) for the
/// tick `tick` of `supervisor`, flown on `odometry` (its state: the last valid odometry)
/// and `reference` (the one in effect, nullptr before any).
/// @param tick_ms [ms] the tick's time so far: the control_step_ms of a safe tick, in which
///        no controller ran (a controller tick reports the controller's own step time).
void fillStatus(const Supervisor& supervisor, const TickResult& tick, const OdometryInput& odometry,
                const ReferenceSamples* reference, const RefusalCounters& refused,
                const RateLoopStats& loop, double tick_ms, npe_control::ControllerStatus& s);

/// The disturbance estimate as npe/disturbance carries it: force [N] in the WORLD frame,
/// torque [N m] in the BODY frame (model.h), although frame_id is the world frame's name.
void disturbanceWrench(const Vector6& d, geometry_msgs::Wrench& w);

/// Both messages of each tick, each published by a RealtimePublisher (the query thread fills
/// a preallocated message under a try-lock; the publisher's thread calls the function).
class StatusPublishers {
 public:
  using StatusFn = std::function<void(const npe_control::ControllerStatus&)>;
  using DisturbanceFn = std::function<void(const geometry_msgs::WrenchStamped&)>;

  /// Both messages carry `world_frame`, npe/status the controller's name.
  StatusPublishers(const std::string& controller, const std::string& world_frame,
                   StatusFn publish_status, DisturbanceFn publish_disturbance);

  /// Starts both publisher threads, under SCHED_FIFO at fifo_priority if > 0. Returns "" or
  /// why the priority was refused.
  std::string start(int fifo_priority);
  /// Publishes the messages still pending, then joins the threads. Idempotent.
  void stop();

  /// Query thread: this tick's messages (fillStatus(), and the wrench the observer explains),
  /// stamped `stamp`. Never waits: a message whose lock is busy is skipped, and counted. No
  /// allocation.
  void publish(const ros::Time& stamp, const Supervisor& supervisor, const TickResult& tick,
               const OdometryInput& odometry, const ReferenceSamples* reference,
               const RefusalCounters& refused, const RateLoopStats& loop, double tick_ms);

  const RealtimePublisher<npe_control::ControllerStatus>& status() const { return status_; }
  const RealtimePublisher<geometry_msgs::WrenchStamped>& disturbance() const {
    return disturbance_;
  }

 private:
  RealtimePublisher<npe_control::ControllerStatus> status_;
  RealtimePublisher<geometry_msgs::WrenchStamped> disturbance_;
};

}  // namespace npe

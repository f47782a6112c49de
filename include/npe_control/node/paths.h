/// @file paths.h
/// npe/predicted_path and npe/reference_path of npe_controller (nav_msgs/Path, at
/// path_rate; doc/interfaces.md "npe_controller"): the states the command in use predicts
/// over the horizon, and the reference samples r1..rN the controller was given. The
/// prediction is the controller's plan (Controller::plannedInputs) rolled out on the
/// prediction model from the tick's state under the tick's disturbance estimate; a
/// controller without a plan (pd), and a safe-mode tick, holds its command. The query
/// thread copies what the rollout needs into a buffer it never waits on, twice a path
/// period; the path timer rolls out and builds the messages. No ROS master needed.
#pragma once

#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/realtime_buffer.h"

#include <nav_msgs/Path.h>
#include <ros/time.h>

#include <Eigen/Core>

#include <memory>
#include <string>

namespace npe {

class PathFeed {
 public:
  /// @param settings the controllers' settings (the prediction model, N, dt)
  /// @param control_rate_hz [Hz] the query thread's rate
  /// @param path_rate_hz [Hz] how often the paths are published (a tick in every
  ///        control_rate_hz / (2 path_rate_hz) is copied)
  PathFeed(const NpeSettings& settings, double control_rate_hz, double path_rate_hz);

  /// Query thread, every tick, after the Supervisor's: no allocation, no lock it waits on,
  /// no exception. `odometry` is the tick's (its state, the last valid one).
  void addTick(const Supervisor& supervisor, const TickResult& tick, const OdometryInput& odometry);

  /// Path timer: the two paths of the newest copied tick, in `frame`, the predicted states
  /// x0..xN stamped stamp + k dt, the references r1..rN stamp + k dt. False (messages
  /// untouched) when no tick was copied since the last call.
  bool build(const std::string& frame, const ros::Time& stamp, nav_msgs::Path& predicted,
             nav_msgs::Path& reference);

 private:
  struct Snapshot {
    Vector12 x0 = Vector12::Zero();
    Vector6 d = Vector6::Zero();
    Eigen::VectorXd U, refs;  // 4N, 12N: sized at construction, copied without allocating
  };

  MpcProblem problem_;  // its model, for the path timer's rollout
  int horizon_;
  long decimation_;
  long ticks_ = 0;
  bool pending_ = false;  // a copy is due (the reader held the buffer last time)
  Snapshot rt_;           // query thread scratch
  std::unique_ptr<RealtimeToNonRtBuffer<Snapshot>> out_;
  Snapshot nrt_;  // path timer
};

}  // namespace npe

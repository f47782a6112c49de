/// @file status.h
/// npe/status and npe/disturbance of npe_controller (doc/interfaces.md "ControllerStatus"),
/// filled from one Supervisor tick, the refused-message counters (inputs.h) and the query
/// thread's loop timing. Nothing algorithmic; no allocation (the query thread calls it every tick).
#pragma once

#include "npe_control/ControllerStatus.h"
#include "npe_control/core/model.h"
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/inputs.h"

#include <geometry_msgs/Wrench.h>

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

}  // namespace npe

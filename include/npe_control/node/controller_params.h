/// @file controller_params.h
/// npe_controller's private parameters (config/ros/npe_controller.yaml, doc/interfaces.md
/// "npe_controller"): every key with its unit and range (params.h refuses the others), then
/// the checks across keys. Setup only (it allocates). No ROS master needed: the namespace
/// is an XmlRpc struct (privateParams()).
#pragma once

#include "npe_control/core/health.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/conversions.h"

#include <xmlrpcpp/XmlRpcValue.h>

#include <memory>
#include <string>

namespace npe {

struct ControllerParams {
  std::string controller = "npe";  ///< npe | lmpc | pd | nmpc
  std::string config;              ///< the NPE settings file (default: the package's npe.yaml)
  std::string table_in, table_out;
  double rate_hz = 200.0;  ///< [Hz] the query thread's
  /// odometry_timeout, hover_hold_time, compensate_odometry_delay
  SupervisorSettings supervision;
  double max_reference_jump_m = 5.0;
  double marker_rate_hz = 5.0, path_rate_hz = 10.0;
  int path_length = 5000;
  OdometryConvention odometry;  ///< world_frame, body_frame, odometry_twist_frame
  int realtime_priority = 0;    ///< SCHED_FIFO of the query thread, 0: normal scheduling
  HealthThresholds health;      ///< diag_*
};

/// Reads the private namespace `params` into `p`; an absent or empty config is
/// `default_config`. Returns "" or why the node must not start, one line that starts with
/// "npe_controller: " (every problem the reader found, else the first failed check).
std::string readControllerParams(const XmlRpc::XmlRpcValue& params,
                                 const std::string& default_config, ControllerParams& p);

/// The node's Supervisor: controller p.controller on the settings of p.config (returned in
/// `settings`), NPE's worker on its own thread at the node's rate. @throws std::exception
/// (settings file, controller) with one line.
std::unique_ptr<Supervisor> makeSupervisor(const ControllerParams& p, NpeSettings& settings);

/// The start-up line: controller, config, horizon and step, rate, odometry timeout and twist
/// frame, table_out, the observer.
std::string describeStartup(const ControllerParams& p, const Supervisor& supervisor);

}  // namespace npe

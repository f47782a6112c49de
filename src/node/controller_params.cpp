#include "npe_control/node/controller_params.h"

#include "npe_control/core/controller.h"
#include "npe_control/node/diagnostics.h"
#include "npe_control/node/params.h"

#include <cstdio>

namespace npe {
namespace {

// printf into a string of any length (a config path may be long).
template <class... Args>
std::string format(const char* fmt, Args... args) {
  const int n = std::snprintf(nullptr, 0, fmt, args...);
  std::string s(n > 0 ? static_cast<std::size_t>(n) : 0, '\0');
  std::snprintf(&s[0], s.size() + 1, fmt, args...);
  return s;
}

}  // namespace

std::string readControllerParams(const XmlRpc::XmlRpcValue& params,
                                 const std::string& default_config, ControllerParams& p) {
  p.config = default_config;
  std::string twist_frame = "child";
  ParamReader r("npe_controller", params);
  r.read("controller", p.controller);
  r.read("config", p.config);
  r.read("table_in", p.table_in);
  r.read("table_out", p.table_out);
  r.read("rate", p.rate_hz, Range::closed(1.0, 2000.0), "Hz");
  r.read("odometry_timeout", p.supervision.odometry_timeout_s, Range::above(0.0), "s");
  r.read("hover_hold_time", p.supervision.hover_hold_time_s, Range::atLeast(0.0), "s");
  r.read("compensate_odometry_delay", p.supervision.compensate_odometry_delay);
  r.read("max_reference_jump", p.max_reference_jump_m, Range::above(0.0), "m");
  r.read("marker_rate", p.marker_rate_hz, Range::aboveUpTo(0.0, 100.0), "Hz");
  r.read("path_rate", p.path_rate_hz, Range::aboveUpTo(0.0, 100.0), "Hz");
  r.read("path_length", p.path_length, Range::closed(2, 1000000));
  r.read("world_frame", p.odometry.world_frame);
  r.read("body_frame", p.odometry.body_frame);
  r.read("odometry_twist_frame", twist_frame, {"child", "world"});
  r.read("realtime_priority", p.realtime_priority, Range::closed(0, 99));
  readHealthThresholds(r, p.health);
  if (!r.ok()) return r.error();
  const std::string bad_thresholds = validateThresholds(p.health, p.supervision.odometry_timeout_s);
  if (!bad_thresholds.empty()) return "npe_controller: " + bad_thresholds;
  if (p.config.empty()) p.config = default_config;
  if (!isControllerName(p.controller))
    return "npe_controller: parameter ~controller: '" + p.controller +
           "' is not one of npe, lmpc, pd, nmpc";
  if (p.odometry.world_frame.empty() || p.odometry.body_frame.empty())
    return "npe_controller: parameters ~world_frame and ~body_frame must not be empty";
  parseTwistFrame(twist_frame, p.odometry.twist_frame);  // one of the choices read() allowed
  return "";
}

std::unique_ptr<Supervisor> makeSupervisor(const ControllerParams& p, NpeSettings& settings) {
  settings = loadSettings(p.config);
  SchedulerOptions options;
  options.mode = WorkerMode::kThreaded;
  options.control_dt_s = 1.0 / p.rate_hz;
  return std::make_unique<Supervisor>(makeController(p.controller, settings, options), settings,
                                      p.supervision);
}

std::string describeStartup(const ControllerParams& p, const Supervisor& supervisor) {
  const OdometryConvention& o = p.odometry;
  return format(
      "controller %s, config %s, N = %d, dt = %.3f s, %.0f Hz, odometry_timeout %.3f s, "
      "odometry twist in the %s frame (%s), table_out '%s', disturbance observer %s",
      p.controller.c_str(), p.config.c_str(), supervisor.horizon(), supervisor.stepSeconds(),
      p.rate_hz, p.supervision.odometry_timeout_s, toString(o.twist_frame),
      o.twist_frame == TwistFrame::kChild ? o.body_frame.c_str() : o.world_frame.c_str(),
      p.table_out.c_str(), supervisor.observer().enabled() ? "on" : "off");
}

}  // namespace npe

/// @file diagnostics.h
/// /diagnostics of npe_controller (diagnostic_msgs/DiagnosticArray, once a second;
/// doc/interfaces.md "npe_controller"): the query thread copies the counters its tick
/// keeps into a buffer it never waits on, and the finished jobs' NLP times into a lock-free
/// ring; the report timer (a spinner thread) takes them, judges them (core/health.h) and
/// builds the message. No ROS master needed (tests drive it directly).
#pragma once

#include "npe_control/core/health.h"
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/realtime_buffer.h"

#include <diagnostic_msgs/DiagnosticArray.h>
#include <ros/time.h>

#include <memory>
#include <string>

namespace npe {

class ParamReader;

/// Reads the diag_* parameters into `t` (ranges checked by the reader; call
/// validateThresholds() after the reader is ok()).
void readHealthThresholds(ParamReader& params, HealthThresholds& t);

/// The report as a DiagnosticArray: one DiagnosticStatus per item, hardware_id
/// `hardware_id`, the values as KeyValues.
void toDiagnostics(const HealthReport& report, const std::string& hardware_id,
                   const ros::Time& stamp, diagnostic_msgs::DiagnosticArray& out);

class DiagnosticsFeed {
 public:
  /// @param thresholds accepted by validateThresholds()
  /// @param nominal_rate_hz [Hz] the query thread's rate
  /// @param name the node's name: item names start with it, and it is the hardware_id
  DiagnosticsFeed(const HealthThresholds& thresholds, double nominal_rate_hz,
                  const std::string& name);

  /// Query thread, every tick, after the Supervisor's: no allocation, no lock it waits on,
  /// no exception. t_s [s] when the tick started (the Supervisor's clock).
  void addTick(const Supervisor& supervisor, const TickResult& tick, const RateLoopStats& loop,
               double t_s);

  /// Report timer: takes what the ticks left since the last call and judges it at now_s [s]
  /// (the ticks' clock); `refused` are the node's input counters (atomics).
  void report(double now_s, const RefusalCounters& refused, const ros::Time& stamp,
              diagnostic_msgs::DiagnosticArray& out);

  const HealthMonitor& monitor() const { return monitor_; }

 private:
  struct Job {
    double nlp_ms;
    bool failed;
  };
  // Query thread.
  HealthSample rt_;
  RealtimeToNonRtBuffer<HealthSample> sample_;
  SpscRing<Job, 1024> jobs_;  // > a second of nmpc's one NLP per tick
  // Report timer.
  HealthSample latest_;
  HealthMonitor monitor_;
  std::string name_;
};

}  // namespace npe

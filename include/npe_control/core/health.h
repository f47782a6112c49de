/// @file health.h
/// The health of a running controller as npe_controller's /diagnostics reports it, once per
/// report period (1 s): the control rate against the nominal rate, deadline misses, the
/// odometry's age and the mode, refused input messages, NPE's table (size, hit rate) and
/// worker (NLP time p99, failures), each with an OK / WARN / ERROR level from thresholds
/// (the node's diag_* parameters, doc/interfaces.md "npe_controller"). ROS-free: the node
/// hands a snapshot of the counters the 200 Hz tick keeps (HealthSample) to the report
/// thread, which calls HealthMonitor; nothing here runs in the 200 Hz thread.
#pragma once

#include "npe_control/core/supervisor.h"

#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>
#include <utility>
#include <vector>

namespace npe {

/// The values of diagnostic_msgs/DiagnosticStatus's OK, WARN and ERROR.
enum class HealthLevel : std::uint8_t { kOk = 0, kWarn = 1, kError = 2 };
const char* toString(HealthLevel level);  ///< "OK", "WARN", "ERROR"

/// "flying", "no odometry", "hover hold", "zero thrust": what the mode means for the vehicle.
const char* describeMode(ControlMode mode);

/// When a reported quantity is WARN or ERROR. Counts are per report (the node reports once
/// a second). The node's parameter of each field is diag_<field> (same unit and range).
struct HealthThresholds {
  /// Control rate, as a fraction of the nominal rate: below warn WARN, below error ERROR.
  /// [0, 1]; error <= warn.
  double rate_warn = 0.95;
  double rate_error = 0.8;
  /// Deadline misses per report: at least this many WARN / ERROR. >= 1; error >= warn.
  int misses_warn = 1;
  int misses_error = 20;
  /// [s] valid odometry older than this while flying: WARN, (0, odometry_timeout]. Older
  /// than odometry_timeout the odometry is stale and the mode a safe one: ERROR.
  double odometry_age_warn = 0.05;
  /// Refused odometry and reference messages per report: at least this many WARN / ERROR.
  /// >= 1; error >= warn.
  int bad_input_warn = 1;
  int bad_input_error = 50;
  /// NPE: fraction of the report's controlled ticks served by a table element below which
  /// the table is WARN, [0, 1]; 0 (the default) never warns: a table learnt from empty
  /// starts at 0.
  double hit_rate_warn = 0.0;
  /// [ms] p99 of the NLP times of the last kJobWindow jobs above which WARN / ERROR. > 0;
  /// error >= warn. Late NLPs mean elements that arrive late (the intermediate controller
  /// flies meanwhile); at nlp.time_limit_s (0.5 s) the solves are being cut off.
  double nlp_p99_warn = 100.0;
  double nlp_p99_error = 500.0;
  /// Fraction of the last kJobWindow jobs that made no element (NLP or element build
  /// failed) at or above which WARN / ERROR, once kMinJobs jobs finished. [0, 1]; error >=
  /// warn.
  double nlp_failures_warn = 0.25;
  double nlp_failures_error = 0.75;
};

/// "" if the thresholds are usable, else one line naming the parameter(s), e.g.
/// "parameter ~diag_rate_error: 0.99 must not exceed ~diag_rate_warn (0.95)".
/// @param odometry_timeout_s [s] the node's odometry_timeout (bounds odometry_age_warn)
std::string validateThresholds(const HealthThresholds& t, double odometry_timeout_s);

/// What the 200 Hz tick knows, copied out of it once per tick (plain data: copying it does
/// not allocate). Times on the node's monotonic clock, 0 at start.
struct HealthSample {
  long ticks = 0;    ///< 0: no tick yet (the other fields are meaningless)
  double t_s = 0.0;  ///< [s] when the last tick started
  long table_ticks = 0, intermediate_ticks = 0, safe_ticks = 0;
  long deadline_misses = 0;
  double last_tick_ms = 0.0, worst_tick_ms = 0.0;  ///< [ms] query thread tick duration
  ControlMode mode = ControlMode::kNoOdometry;
  double odometry_age_s = kNoOdometryAge;  ///< [s] at the last tick
  bool has_table = false;                  ///< npe
  int table_size = 0, table_capacity = 0;
  long jobs_posted = 0, elements_added = 0, job_failures = 0;
  std::uint64_t bad_odometry = 0, bad_reference = 0;  ///< refused messages since start
};

/// One report item: a diagnostic_msgs/DiagnosticStatus.
struct HealthItem {
  std::string name;  ///< "<prefix>: control loop", ": odometry", ": inputs", ": table", ": worker"
  HealthLevel level = HealthLevel::kOk;
  std::string message;  ///< the reasons for the level ("; "-separated), or a summary when OK
  std::vector<std::pair<std::string, std::string>> values;  ///< key, value (with its unit)
};

struct HealthReport {
  HealthLevel level = HealthLevel::kOk;  ///< the worst item's
  std::vector<HealthItem> items;
};

/// Thread rules: one thread (the report timer). Allocates; never on the 200 Hz path.
class HealthMonitor {
 public:
  static constexpr std::size_t kJobWindow = 100;  ///< jobs the NLP p99 and failures look at
  static constexpr std::size_t kMinJobs = 4;      ///< failures are judged from this many jobs

  /// @param thresholds validateThresholds() must have accepted them (not checked again)
  /// @param nominal_rate_hz [Hz] the rate the tick should keep (the node's rate)
  /// @param prefix item names start with it (the node's name)
  HealthMonitor(const HealthThresholds& thresholds, double nominal_rate_hz, std::string prefix);

  /// A worker job finished (or, for nmpc, the tick solved its NLP): its NLP time [ms] and
  /// whether it made no element.
  void addJob(double nlp_ms, bool failed);

  /// The report at now_s [s] (the samples' clock) for the newest sample; rates and counts
  /// per report are against the previous call's sample (the first: against the start).
  /// A sample that did not move on since the previous call (no tick in between) is an
  /// ERROR of the control loop.
  const HealthReport& assess(double now_s, const HealthSample& sample);

  /// NLP time p99 of the window [ms], 0 without jobs.
  double nlpP99Ms() const;

 private:
  HealthThresholds thresholds_;
  double nominal_rate_hz_;
  std::string prefix_;
  HealthSample previous_;
  bool have_previous_ = false;
  std::deque<std::pair<double, bool>> jobs_;  // (nlp ms, failed), newest last
  HealthReport report_;
};

}  // namespace npe

#include "npe_control/core/health.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

namespace npe {
namespace {

// A tick that started this many periods before the report, and none since: the loop stalls.
constexpr double kStallPeriods = 20.0;

std::string fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), format, v);
  return buf;
}

std::string count(long n) { return std::to_string(n); }

// Raises item's level to `level` with `reason` appended to its message.
void raise(HealthItem& item, HealthLevel level, const std::string& reason) {
  if (level > item.level) item.level = level;
  item.message += (item.message.empty() ? "" : "; ") + reason;
}

// WARN / ERROR of a quantity that is bad when large.
void judgeHigh(HealthItem& item, double value, double warn, double error,
               const std::string& reason) {
  if (value >= error)
    raise(item, HealthLevel::kError, reason);
  else if (value >= warn)
    raise(item, HealthLevel::kWarn, reason);
}

}  // namespace

const char* toString(HealthLevel level) {
  switch (level) {
    case HealthLevel::kOk:
      return "OK";
    case HealthLevel::kWarn:
      return "WARN";
    case HealthLevel::kError:
      return "ERROR";
  }
  return "?";
}

const char* describeMode(ControlMode mode) {
  switch (mode) {
    case ControlMode::kControl:
      return "flying";
    case ControlMode::kNoOdometry:
      return "no odometry";
    case ControlMode::kStaleHover:
      return "hover hold";
    case ControlMode::kStaleZero:
      return "zero thrust";
  }
  return "?";
}

std::string validateThresholds(const HealthThresholds& t, double odometry_timeout_s) {
  char buf[256];
  const auto fraction = [&](const char* key, double v) {
    if (v >= 0.0 && v <= 1.0) return false;
    std::snprintf(buf, sizeof(buf), "parameter ~diag_%s: %g is outside [0, 1]", key, v);
    return true;
  };
  const auto positive = [&](const char* key, double v, const char* unit) {
    if (v > 0.0 && std::isfinite(v)) return false;
    std::snprintf(buf, sizeof(buf), "parameter ~diag_%s: %g %s is outside > 0", key, v, unit);
    return true;
  };
  const auto atLeastOne = [&](const char* key, int v) {
    if (v >= 1) return false;
    std::snprintf(buf, sizeof(buf), "parameter ~diag_%s: %d is outside >= 1", key, v);
    return true;
  };
  // error beyond warn, in the direction of `larger_is_worse`.
  const auto ordered = [&](const char* error_key, double error, const char* warn_key, double warn,
                           bool larger_is_worse) {
    if (larger_is_worse ? error >= warn : error <= warn) return false;
    std::snprintf(buf, sizeof(buf), "parameter ~diag_%s: %g must not be %s ~diag_%s (%g)",
                  error_key, error, larger_is_worse ? "below" : "above", warn_key, warn);
    return true;
  };
  if (fraction("rate_warn", t.rate_warn) || fraction("rate_error", t.rate_error) ||
      ordered("rate_error", t.rate_error, "rate_warn", t.rate_warn, false) ||
      atLeastOne("misses_warn", t.misses_warn) || atLeastOne("misses_error", t.misses_error) ||
      ordered("misses_error", t.misses_error, "misses_warn", t.misses_warn, true) ||
      positive("odometry_age_warn", t.odometry_age_warn, "s") ||
      atLeastOne("bad_input_warn", t.bad_input_warn) ||
      atLeastOne("bad_input_error", t.bad_input_error) ||
      ordered("bad_input_error", t.bad_input_error, "bad_input_warn", t.bad_input_warn, true) ||
      fraction("hit_rate_warn", t.hit_rate_warn) ||
      positive("nlp_p99_warn", t.nlp_p99_warn, "ms") ||
      positive("nlp_p99_error", t.nlp_p99_error, "ms") ||
      ordered("nlp_p99_error", t.nlp_p99_error, "nlp_p99_warn", t.nlp_p99_warn, true) ||
      fraction("nlp_failures_warn", t.nlp_failures_warn) ||
      fraction("nlp_failures_error", t.nlp_failures_error) ||
      ordered("nlp_failures_error", t.nlp_failures_error, "nlp_failures_warn", t.nlp_failures_warn,
              true))
    return buf;
  if (t.odometry_age_warn > odometry_timeout_s) {
    std::snprintf(buf, sizeof(buf),
                  "parameter ~diag_odometry_age_warn: %g s must not exceed ~odometry_timeout "
                  "(%g s): older odometry is stale (ERROR) before it could warn",
                  t.odometry_age_warn, odometry_timeout_s);
    return buf;
  }
  return "";
}

HealthMonitor::HealthMonitor(const HealthThresholds& thresholds, double nominal_rate_hz,
                             std::string prefix)
    : thresholds_(thresholds), nominal_rate_hz_(nominal_rate_hz), prefix_(std::move(prefix)) {}

void HealthMonitor::addJob(double nlp_ms, bool failed) {
  jobs_.emplace_back(nlp_ms, failed);
  if (jobs_.size() > kJobWindow) jobs_.pop_front();
}

double HealthMonitor::nlpP99Ms() const {
  if (jobs_.empty()) return 0.0;
  std::vector<double> t;
  t.reserve(jobs_.size());
  for (const auto& j : jobs_) t.push_back(j.first);
  std::sort(t.begin(), t.end());
  // The nearest rank: with fewer than 100 jobs, the largest.
  const std::size_t rank = static_cast<std::size_t>(std::ceil(0.99 * t.size()));
  return t[std::max<std::size_t>(rank, 1) - 1];
}

const HealthReport& HealthMonitor::assess(double now_s, const HealthSample& s) {
  // The first report counts from the first tick, at the start of the clock (counters 0).
  HealthSample before;
  before.ticks = 1;
  if (have_previous_) before = previous_;
  const long ticks = s.ticks - before.ticks;
  const long controlled = ticks - (s.safe_ticks - before.safe_ticks);  // this report's
  HealthReport& r = report_;
  r.items.assign(5, HealthItem());

  // Control loop: ticks per second of the ticks' own clock, so that the report's timer
  // jitter does not show as a rate.
  HealthItem& loop = r.items[0];
  loop.name = prefix_ + ": control loop";
  const double since_tick_s = now_s - s.t_s;
  const double span_s = s.t_s - before.t_s;
  const double rate_hz = ticks > 0 && span_s > 0.0 ? ticks / span_s : 0.0;
  const long misses = s.deadline_misses - before.deadline_misses;
  if (s.ticks == 0) {
    raise(loop, HealthLevel::kError, "no control tick yet");
  } else if (ticks <= 0 || since_tick_s > kStallPeriods / nominal_rate_hz_) {
    raise(loop, HealthLevel::kError, "no control tick for " + fmt("%.3f", since_tick_s) + " s");
  } else {
    const std::string why = "rate " + fmt("%.1f", rate_hz) + " Hz < ";
    if (rate_hz < thresholds_.rate_error * nominal_rate_hz_)
      raise(loop, HealthLevel::kError,
            why + fmt("%g", thresholds_.rate_error) + " x " + fmt("%g", nominal_rate_hz_) + " Hz");
    else if (rate_hz < thresholds_.rate_warn * nominal_rate_hz_)
      raise(loop, HealthLevel::kWarn,
            why + fmt("%g", thresholds_.rate_warn) + " x " + fmt("%g", nominal_rate_hz_) + " Hz");
  }
  judgeHigh(loop, misses, thresholds_.misses_warn, thresholds_.misses_error,
            count(misses) + " deadline misses since the last report");
  if (loop.level == HealthLevel::kOk) loop.message = fmt("%.1f Hz", rate_hz) + ", no deadline miss";
  loop.values = {{"rate [Hz]", fmt("%.2f", rate_hz)},
                 {"nominal rate [Hz]", fmt("%g", nominal_rate_hz_)},
                 {"deadline misses since the last report", count(misses)},
                 {"deadline misses", count(s.deadline_misses)},
                 {"last tick [ms]", fmt("%.3f", s.last_tick_ms)},
                 {"worst tick [ms]", fmt("%.3f", s.worst_tick_ms)},
                 {"ticks", count(s.ticks)}};

  // Mode: why the command is what it is; a safe mode is an ERROR, one that ended since the
  // last report a WARN (a short dropout that the snapshot alone would not show).
  HealthItem& mode = r.items[1];
  mode.name = prefix_ + ": mode";
  const long safe = s.safe_ticks - before.safe_ticks;
  const bool stale = s.mode == ControlMode::kStaleHover || s.mode == ControlMode::kStaleZero;
  if (s.ticks == 0) {
    raise(mode, HealthLevel::kError, "no control tick yet");
  } else if (s.mode == ControlMode::kNoOdometry) {
    raise(mode, HealthLevel::kError, "no valid odometry yet: zero thrust");
  } else if (stale) {
    raise(mode, HealthLevel::kError,
          std::string(describeMode(s.mode)) + ": odometry stale or refused, last valid " +
              fmt("%.3f", s.odometry_age_s) + " s ago");
  } else {
    if (s.odometry_age_s > thresholds_.odometry_age_warn)
      raise(mode, HealthLevel::kWarn,
            "odometry " + fmt("%.3f", s.odometry_age_s) + " s old (> " +
                fmt("%g", thresholds_.odometry_age_warn) + " s)");
    if (safe > 0)
      raise(mode, HealthLevel::kWarn,
            count(safe) + " safe-mode ticks since the last report (odometry stale or refused)");
  }
  if (mode.level == HealthLevel::kOk) mode.message = describeMode(s.mode);
  mode.values = {
      {"mode", describeMode(s.mode)},
      {"odometry age [s]",
       s.odometry_age_s >= kNoOdometryAge ? std::string("none") : fmt("%.4f", s.odometry_age_s)},
      {"odometry stale", stale ? "yes" : "no"},
      {"safe-mode ticks since the last report", count(safe)},
      {"safe-mode ticks", count(s.safe_ticks)}};

  // Inputs: refused messages since the last report.
  HealthItem& inputs = r.items[2];
  inputs.name = prefix_ + ": inputs";
  const long bad_odometry = static_cast<long>(s.bad_odometry - before.bad_odometry);
  const long bad_reference = static_cast<long>(s.bad_reference - before.bad_reference);
  judgeHigh(inputs, bad_odometry + bad_reference, thresholds_.bad_input_warn,
            thresholds_.bad_input_error,
            count(bad_odometry) + " odometry and " + count(bad_reference) +
                " reference messages refused since the last report");
  if (inputs.level == HealthLevel::kOk) inputs.message = "no message refused";
  inputs.values = {{"refused odometry since the last report", count(bad_odometry)},
                   {"refused references since the last report", count(bad_reference)},
                   {"refused odometry", std::to_string(s.bad_odometry)},
                   {"refused references", std::to_string(s.bad_reference)}};

  // Table: size and how much of the flying it did.
  HealthItem& table = r.items[3];
  table.name = prefix_ + ": table";
  const long hits = s.table_ticks - before.table_ticks;
  const long intermediate = s.intermediate_ticks - before.intermediate_ticks;
  const double hit_rate = controlled > 0 ? static_cast<double>(hits) / controlled : 0.0;
  if (!s.has_table) {
    table.message = "no table (not npe)";
  } else {
    if (controlled > 0 && hit_rate < thresholds_.hit_rate_warn)
      raise(table, HealthLevel::kWarn,
            "hit rate " + fmt("%.3f", hit_rate) + " < " + fmt("%g", thresholds_.hit_rate_warn));
    if (table.level == HealthLevel::kOk)
      table.message = count(s.table_size) + " of " + count(s.table_capacity) +
                      " elements, hit rate " + fmt("%.3f", hit_rate);
    table.values = {
        {"table size", count(s.table_size)},
        {"table capacity", count(s.table_capacity)},
        {"hit rate since the last report", controlled > 0 ? fmt("%.4f", hit_rate) : "-"},
        {"intermediate fraction since the last report",
         controlled > 0 ? fmt("%.4f", static_cast<double>(intermediate) / controlled) : "-"},
        {"elements added", count(s.elements_added)}};
  }

  // Worker: NLP time and failures over the last jobs.
  HealthItem& worker = r.items[4];
  worker.name = prefix_ + ": worker";
  std::size_t failed = 0;
  for (const auto& j : jobs_) failed += j.second ? 1 : 0;
  const double p99 = nlpP99Ms();
  const double failure_fraction = jobs_.empty() ? 0.0 : static_cast<double>(failed) / jobs_.size();
  if (!jobs_.empty()) {
    const std::string window = " over the last " + count(static_cast<long>(jobs_.size())) + " jobs";
    judgeHigh(worker, p99, thresholds_.nlp_p99_warn, thresholds_.nlp_p99_error,
              "NLP time p99 " + fmt("%.1f", p99) + " ms" + window);
    if (jobs_.size() >= kMinJobs)
      judgeHigh(worker, failure_fraction, thresholds_.nlp_failures_warn,
                thresholds_.nlp_failures_error,
                count(static_cast<long>(failed)) + " jobs without an element" + window);
  }
  if (worker.level == HealthLevel::kOk)
    worker.message = jobs_.empty() ? (s.has_table ? "no job finished yet" : "no NLP (not npe)")
                                   : "NLP p99 " + fmt("%.1f", p99) + " ms";
  worker.values = {{"jobs in the window", count(static_cast<long>(jobs_.size()))},
                   {"NLP time p99 over the window [ms]", fmt("%.2f", p99)},
                   {"failed jobs in the window", count(static_cast<long>(failed))},
                   {"jobs posted", count(s.jobs_posted)},
                   {"failed jobs", count(s.job_failures)}};

  r.level = HealthLevel::kOk;
  for (const auto& item : r.items) r.level = std::max(r.level, item.level);
  if (s.ticks > 0) {
    previous_ = s;
    have_previous_ = true;
  }
  return r;
}

}  // namespace npe

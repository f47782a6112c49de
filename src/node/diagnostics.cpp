#include "npe_control/node/diagnostics.h"

#include "npe_control/node/params.h"

#include <diagnostic_msgs/DiagnosticStatus.h>

namespace npe {

static_assert(static_cast<int>(HealthLevel::kOk) == diagnostic_msgs::DiagnosticStatus::OK &&
                  static_cast<int>(HealthLevel::kWarn) == diagnostic_msgs::DiagnosticStatus::WARN &&
                  static_cast<int>(HealthLevel::kError) == diagnostic_msgs::DiagnosticStatus::ERROR,
              "HealthLevel's values are DiagnosticStatus's levels");

void readHealthThresholds(ParamReader& params, HealthThresholds& t) {
  params.read("diag_rate_warn", t.rate_warn, Range::closed(0.0, 1.0), "x rate");
  params.read("diag_rate_error", t.rate_error, Range::closed(0.0, 1.0), "x rate");
  params.read("diag_misses_warn", t.misses_warn, Range::closed(1, 1000000));
  params.read("diag_misses_error", t.misses_error, Range::closed(1, 1000000));
  params.read("diag_odometry_age_warn", t.odometry_age_warn, Range::above(0.0), "s");
  params.read("diag_bad_input_warn", t.bad_input_warn, Range::closed(1, 1000000));
  params.read("diag_bad_input_error", t.bad_input_error, Range::closed(1, 1000000));
  params.read("diag_hit_rate_warn", t.hit_rate_warn, Range::closed(0.0, 1.0), "(fraction)");
  params.read("diag_nlp_p99_warn", t.nlp_p99_warn, Range::above(0.0), "ms");
  params.read("diag_nlp_p99_error", t.nlp_p99_error, Range::above(0.0), "ms");
  params.read("diag_nlp_failures_warn", t.nlp_failures_warn, Range::closed(0.0, 1.0), "(fraction)");
  params.read("diag_nlp_failures_error", t.nlp_failures_error, Range::closed(0.0, 1.0),
              "(fraction)");
}

void toDiagnostics(const HealthReport& report, const std::string& hardware_id,
                   const ros::Time& stamp, diagnostic_msgs::DiagnosticArray& out) {
  out.header.stamp = stamp;
  out.status.resize(report.items.size());
  for (std::size_t i = 0; i < report.items.size(); ++i) {
    const HealthItem& item = report.items[i];
    diagnostic_msgs::DiagnosticStatus& s = out.status[i];
    s.level = static_cast<std::uint8_t>(item.level);
    s.name = item.name;
    s.message = item.message;
    s.hardware_id = hardware_id;
    s.values.resize(item.values.size());
    for (std::size_t k = 0; k < item.values.size(); ++k) {
      s.values[k].key = item.values[k].first;
      s.values[k].value = item.values[k].second;
    }
  }
}

DiagnosticsFeed::DiagnosticsFeed(const HealthThresholds& thresholds, double nominal_rate_hz,
                                 const std::string& name)
    : monitor_(thresholds, nominal_rate_hz, name), name_(name) {}

void DiagnosticsFeed::addTick(const Supervisor& supervisor, const TickResult& tick,
                              const RateLoopStats& loop, double t_s) {
  const SupervisorCounters& n = supervisor.counters();
  const NpeScheduler* npe = supervisor.controller().scheduler();
  HealthSample& s = rt_;
  s.ticks = n.ticks;
  s.t_s = t_s;
  s.table_ticks = n.table_ticks;
  s.intermediate_ticks = n.intermediate_ticks;
  s.safe_ticks = n.safe_ticks;
  s.deadline_misses = loop.misses;
  s.last_tick_ms = loop.last_tick_ms;
  s.worst_tick_ms = loop.worst_tick_ms;
  s.mode = tick.mode;
  s.odometry_age_s = tick.odometry_age_s;
  s.has_table = npe != nullptr;
  s.jobs_posted = n.jobs_posted;
  if (npe) {
    s.table_size = npe->table().size();
    s.table_capacity = npe->table().maxSize();
    s.elements_added = npe->counters().elements_added;
    s.job_failures = npe->counters().nlp_failures + npe->counters().build_failures;
  }
  const ControlReport& c = tick.control;
  // A full ring drops the job (the p99 then misses it); it never waits.
  if (c.job_finished) jobs_.push(Job{c.job_nlp_ms, !c.element_added});
  if (c.nlp_solved) jobs_.push(Job{c.nlp_ms, false});
  // If the report timer holds the buffer now, the next tick's copy goes in instead.
  sample_.tryWriteFromRT(s);
}

void DiagnosticsFeed::report(double now_s, const RefusalCounters& refused, const ros::Time& stamp,
                             diagnostic_msgs::DiagnosticArray& out) {
  sample_.readIfNew(latest_);  // else the previous one: no tick since, which is judged
  Job job;
  while (jobs_.pop(job)) monitor_.addJob(job.nlp_ms, job.failed);
  HealthSample s = latest_;
  s.bad_odometry = refused.odometryTotal();
  s.bad_reference = refused.referenceTotal();
  toDiagnostics(monitor_.assess(now_s, s), name_, stamp, out);
}

}  // namespace npe

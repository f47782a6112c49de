// The health levels of /diagnostics (core/health.h): each item's OK / WARN / ERROR at and
// around its thresholds, counts per report against the previous report's sample, a loop
// that stopped ticking, a dropout between two reports, and the thresholds' validation.
#include "npe_control/core/health.h"

#include <gtest/gtest.h>

#include <string>

namespace npe {
namespace {

constexpr double kRate = 200.0;

// The items in their fixed order.
enum Item { kLoop = 0, kMode = 1, kInputs = 2, kTable = 3, kWorker = 4 };

// A healthy NPE flight: `seconds` of ticks at 200 Hz, all controlled, 3 in 4 from the table.
HealthSample flying(double seconds) {
  HealthSample s;
  s.ticks = static_cast<long>(seconds * kRate) + 1;
  s.t_s = seconds;
  s.table_ticks = (s.ticks * 3) / 4;
  s.intermediate_ticks = s.ticks - s.table_ticks;
  s.mode = ControlMode::kControl;
  s.odometry_age_s = 0.004;
  s.has_table = true;
  s.table_size = 12;
  s.table_capacity = 100;
  return s;
}

std::string value(const HealthItem& item, const std::string& key) {
  for (const auto& kv : item.values)
    if (kv.first == key) return kv.second;
  return "<missing " + key + ">";
}

TEST(Health, AHealthyFlightIsOk) {
  HealthMonitor m(HealthThresholds(), kRate, "npe_controller");
  const HealthReport& r = m.assess(1.001, flying(1.0));
  ASSERT_EQ(r.items.size(), 5u);
  EXPECT_EQ(r.level, HealthLevel::kOk);
  for (const auto& item : r.items) EXPECT_EQ(item.level, HealthLevel::kOk) << item.name;
  EXPECT_EQ(r.items[kLoop].name, "npe_controller: control loop");
  EXPECT_EQ(r.items[kMode].name, "npe_controller: mode");
  EXPECT_EQ(r.items[kMode].message, "flying");
  EXPECT_EQ(value(r.items[kLoop], "rate [Hz]"), "200.00");
  EXPECT_EQ(value(r.items[kTable], "table size"), "12");
  EXPECT_EQ(value(r.items[kTable], "hit rate since the last report"), "0.7500");
  EXPECT_EQ(r.items[kWorker].message, "no job finished yet");
}

TEST(Health, ControlRateAgainstItsThresholds) {
  HealthThresholds t;  // warn below 190 Hz, error below 160 Hz
  HealthMonitor m(t, kRate, "n");
  HealthSample s = flying(1.0);
  m.assess(1.0, s);
  const auto next = [&](long ticks) {
    s.ticks += ticks;
    s.table_ticks += ticks;
    s.t_s += 1.0;
    return m.assess(s.t_s, s).items[kLoop];
  };
  EXPECT_EQ(next(191).level, HealthLevel::kOk);
  EXPECT_EQ(next(189).level, HealthLevel::kWarn);
  const HealthItem err = next(159);
  EXPECT_EQ(err.level, HealthLevel::kError);
  EXPECT_NE(err.message.find("rate 159.0 Hz < 0.8 x 200 Hz"), std::string::npos) << err.message;
  EXPECT_EQ(next(160).level, HealthLevel::kWarn);
  EXPECT_EQ(next(200).level, HealthLevel::kOk);
}

TEST(Health, TheRateIsTheTicksOwnClockNotTheReportTimers) {
  HealthMonitor m(HealthThresholds(), kRate, "n");
  HealthSample s = flying(1.0);
  m.assess(1.0, s);
  // The report comes 0.2 s late; the ticks kept 200 Hz up to the last one, 1 ms ago.
  s.ticks += 240;
  s.t_s += 1.2;
  const HealthItem& loop = m.assess(s.t_s + 0.001, s).items[kLoop];
  EXPECT_EQ(loop.level, HealthLevel::kOk) << loop.message;
  EXPECT_EQ(value(loop, "rate [Hz]"), "200.00");
}

TEST(Health, ALoopThatStoppedIsAnError) {
  HealthMonitor m(HealthThresholds(), kRate, "n");
  HealthSample s = flying(1.0);
  m.assess(1.0, s);
  // No tick since the last report: the same sample again.
  HealthItem loop = m.assess(2.0, s).items[kLoop];
  EXPECT_EQ(loop.level, HealthLevel::kError);
  EXPECT_NE(loop.message.find("no control tick for 1.000 s"), std::string::npos) << loop.message;
  // Ticks in the report, but the newest started 20 periods (0.1 s) ago or more: stopped.
  s.ticks += 200;
  s.t_s += 1.0;
  EXPECT_EQ(m.assess(s.t_s + 0.099, s).items[kLoop].level, HealthLevel::kOk);
  s.ticks += 200;
  s.t_s += 1.0;
  EXPECT_EQ(m.assess(s.t_s + 0.101, s).items[kLoop].level, HealthLevel::kError);
  // Before any tick.
  HealthMonitor fresh(HealthThresholds(), kRate, "n");
  EXPECT_EQ(fresh.assess(1.0, HealthSample()).items[kLoop].level, HealthLevel::kError);
  EXPECT_EQ(fresh.assess(1.0, HealthSample()).items[kMode].level, HealthLevel::kError);
}

TEST(Health, DeadlineMissesPerReport) {
  HealthThresholds t;
  t.misses_warn = 2;
  t.misses_error = 5;
  HealthMonitor m(t, kRate, "n");
  HealthSample s = flying(1.0);
  s.deadline_misses = 1;  // counted since the start in the first report
  EXPECT_EQ(m.assess(1.0, s).items[kLoop].level, HealthLevel::kOk);
  const auto next = [&](long misses) {
    s.ticks += 200;
    s.t_s += 1.0;
    s.deadline_misses += misses;
    return m.assess(s.t_s, s).items[kLoop];
  };
  EXPECT_EQ(next(1).level, HealthLevel::kOk);
  EXPECT_EQ(next(2).level, HealthLevel::kWarn);
  EXPECT_EQ(next(4).level, HealthLevel::kWarn);
  const HealthItem err = next(5);
  EXPECT_EQ(err.level, HealthLevel::kError);
  EXPECT_EQ(value(err, "deadline misses since the last report"), "5");
  EXPECT_EQ(value(err, "deadline misses"), "13");
  EXPECT_EQ(next(0).level, HealthLevel::kOk);
}

TEST(Health, StaleOdometryIsAnErrorAndRecoveryOk) {
  HealthMonitor m(HealthThresholds(), kRate, "n");
  HealthSample s = flying(1.0);
  EXPECT_EQ(m.assess(1.0, s).items[kMode].level, HealthLevel::kOk);
  // Valid but older than diag_odometry_age_warn (0.05 s): WARN.
  s.ticks += 200, s.t_s += 1.0, s.odometry_age_s = 0.06;
  const HealthItem old = m.assess(s.t_s, s).items[kMode];
  EXPECT_EQ(old.level, HealthLevel::kWarn);
  EXPECT_NE(old.message.find("odometry 0.060 s old (> 0.05 s)"), std::string::npos) << old.message;
  // Stale: hover hold, then zero thrust; both ERROR, and so is the overall level.
  s.ticks += 200, s.t_s += 1.0, s.safe_ticks += 120, s.mode = ControlMode::kStaleHover;
  s.odometry_age_s = 0.7;
  const HealthReport& hover = m.assess(s.t_s, s);
  EXPECT_EQ(hover.level, HealthLevel::kError);
  EXPECT_EQ(hover.items[kMode].level, HealthLevel::kError);
  EXPECT_EQ(value(hover.items[kMode], "mode"), "hover hold");
  EXPECT_EQ(value(hover.items[kMode], "odometry stale"), "yes");
  EXPECT_NE(hover.items[kMode].message.find("hover hold: odometry stale or refused, last valid "
                                            "0.700 s ago"),
            std::string::npos);
  s.ticks += 200, s.t_s += 1.0, s.safe_ticks += 200, s.mode = ControlMode::kStaleZero;
  s.odometry_age_s = 2.3;
  const HealthItem zero = m.assess(s.t_s, s).items[kMode];
  EXPECT_EQ(zero.level, HealthLevel::kError);
  EXPECT_EQ(value(zero, "mode"), "zero thrust");
  // Back: the report that saw safe ticks is a WARN, the next one OK.
  s.ticks += 200, s.t_s += 1.0, s.safe_ticks += 30, s.mode = ControlMode::kControl;
  s.odometry_age_s = 0.003;
  const HealthItem back = m.assess(s.t_s, s).items[kMode];
  EXPECT_EQ(back.level, HealthLevel::kWarn);
  EXPECT_NE(back.message.find("30 safe-mode ticks"), std::string::npos) << back.message;
  s.ticks += 200, s.t_s += 1.0;
  EXPECT_EQ(m.assess(s.t_s, s).level, HealthLevel::kOk);
  // No odometry at all: zero thrust, ERROR.
  HealthMonitor fresh(HealthThresholds(), kRate, "n");
  HealthSample none = flying(1.0);
  none.mode = ControlMode::kNoOdometry;
  none.odometry_age_s = kNoOdometryAge;
  const HealthItem waiting = fresh.assess(1.0, none).items[kMode];
  EXPECT_EQ(waiting.level, HealthLevel::kError);
  EXPECT_EQ(value(waiting, "odometry age [s]"), "none");
}

TEST(Health, RefusedInputsPerReport) {
  HealthThresholds t;
  t.bad_input_warn = 3;
  t.bad_input_error = 10;
  HealthMonitor m(t, kRate, "n");
  HealthSample s = flying(1.0);
  s.bad_odometry = 2;
  EXPECT_EQ(m.assess(1.0, s).items[kInputs].level, HealthLevel::kOk);
  const auto next = [&](std::uint64_t odometry, std::uint64_t reference) {
    s.ticks += 200, s.t_s += 1.0;
    s.bad_odometry += odometry;
    s.bad_reference += reference;
    return m.assess(s.t_s, s).items[kInputs];
  };
  EXPECT_EQ(next(1, 1).level, HealthLevel::kOk);
  EXPECT_EQ(next(1, 2).level, HealthLevel::kWarn);
  const HealthItem err = next(4, 6);
  EXPECT_EQ(err.level, HealthLevel::kError);
  EXPECT_EQ(value(err, "refused odometry since the last report"), "4");
  EXPECT_EQ(value(err, "refused references"), "9");
  EXPECT_EQ(next(0, 0).level, HealthLevel::kOk);
}

TEST(Health, HitRateWarnsOnlyWhenAsked) {
  HealthThresholds t;
  HealthMonitor quiet(t, kRate, "n");
  HealthSample s = flying(1.0);
  s.table_ticks = 0;  // a table learning from empty
  EXPECT_EQ(quiet.assess(1.0, s).items[kTable].level, HealthLevel::kOk);
  t.hit_rate_warn = 0.5;
  HealthMonitor m(t, kRate, "n");
  EXPECT_EQ(m.assess(1.0, s).items[kTable].level, HealthLevel::kWarn);
  // The next report: 150 of 200 controlled ticks from the table, 40 safe ones not counted.
  s.ticks += 240, s.t_s += 1.2, s.safe_ticks += 40, s.table_ticks += 150;
  const HealthItem& table = m.assess(s.t_s, s).items[kTable];
  EXPECT_EQ(table.level, HealthLevel::kOk) << table.message;
  EXPECT_EQ(value(table, "hit rate since the last report"), "0.7500");
  // A baseline has no table: never WARN.
  HealthSample lmpc = flying(1.0);
  lmpc.has_table = false;
  lmpc.table_ticks = 0;
  HealthMonitor b(t, kRate, "n");
  EXPECT_EQ(b.assess(1.0, lmpc).items[kTable].level, HealthLevel::kOk);
}

TEST(Health, NlpTimeP99AndFailuresOverTheLastJobs) {
  HealthThresholds t;  // p99 warn 100 ms, error 500 ms; failures warn 0.25, error 0.75
  HealthMonitor m(t, kRate, "n");
  HealthSample s = flying(1.0);
  const auto report = [&]() {
    s.ticks += 200, s.t_s += 1.0;
    return m.assess(s.t_s, s).items[kWorker];
  };
  for (int i = 0; i < 99; ++i) m.addJob(5.0, false);
  m.addJob(150.0, false);  // the p99 of 100 jobs is the 99th smallest
  EXPECT_EQ(m.nlpP99Ms(), 5.0);
  EXPECT_EQ(report().level, HealthLevel::kOk);
  m.addJob(120.0, false);  // pushes the oldest out: 98 x 5 ms, 120, 150
  EXPECT_EQ(m.nlpP99Ms(), 120.0);
  const HealthItem slow = report();
  EXPECT_EQ(slow.level, HealthLevel::kWarn);
  EXPECT_NE(slow.message.find("NLP time p99 120.0 ms over the last 100 jobs"), std::string::npos)
      << slow.message;
  m.addJob(600.0, false);
  m.addJob(700.0, false);
  EXPECT_EQ(report().level, HealthLevel::kError);

  // Failures: judged from kMinJobs jobs on.
  HealthMonitor f(t, kRate, "n");
  HealthSample g = flying(1.0);
  const auto jobs = [&](int n, bool failed) {
    for (int i = 0; i < n; ++i) f.addJob(1.0, failed);
    g.ticks += 200, g.t_s += 1.0;
    return f.assess(g.t_s, g).items[kWorker].level;
  };
  EXPECT_EQ(jobs(3, true), HealthLevel::kOk);      // 3 jobs: too few to judge
  EXPECT_EQ(jobs(1, false), HealthLevel::kError);  // 3 of 4 failed: 0.75
  EXPECT_EQ(jobs(2, false), HealthLevel::kWarn);   // 3 of 6: 0.5
  EXPECT_EQ(jobs(6, false), HealthLevel::kWarn);   // 3 of 12: 0.25
  EXPECT_EQ(jobs(1, false), HealthLevel::kOk);     // 3 of 13
}

TEST(Health, ThresholdsAreValidatedWithOneLine) {
  EXPECT_EQ(validateThresholds(HealthThresholds(), 0.1), "");
  HealthThresholds t;
  t.rate_error = 0.99;
  EXPECT_EQ(validateThresholds(t, 0.1),
            "parameter ~diag_rate_error: 0.99 must not be above ~diag_rate_warn (0.95)");
  t = HealthThresholds();
  t.misses_error = 0;
  EXPECT_EQ(validateThresholds(t, 0.1), "parameter ~diag_misses_error: 0 is outside >= 1");
  t = HealthThresholds();
  t.bad_input_error = 1;
  t.bad_input_warn = 2;
  EXPECT_EQ(validateThresholds(t, 0.1),
            "parameter ~diag_bad_input_error: 1 must not be below ~diag_bad_input_warn (2)");
  t = HealthThresholds();
  t.nlp_p99_error = 50.0;
  EXPECT_EQ(validateThresholds(t, 0.1),
            "parameter ~diag_nlp_p99_error: 50 must not be below ~diag_nlp_p99_warn (100)");
  t = HealthThresholds();
  t.nlp_failures_warn = 1.5;
  EXPECT_EQ(validateThresholds(t, 0.1), "parameter ~diag_nlp_failures_warn: 1.5 is outside [0, 1]");
  t = HealthThresholds();
  t.odometry_age_warn = 0.2;
  const std::string age = validateThresholds(t, 0.1);
  EXPECT_EQ(age.find("parameter ~diag_odometry_age_warn: 0.2 s must not exceed ~odometry_timeout "
                     "(0.1 s)"),
            0u)
      << age;
  EXPECT_EQ(age.find('\n'), std::string::npos);
  t.odometry_age_warn = 0.0;
  EXPECT_EQ(validateThresholds(t, 0.1), "parameter ~diag_odometry_age_warn: 0 s is outside > 0");
}

TEST(Health, LevelNames) {
  EXPECT_STREQ(toString(HealthLevel::kOk), "OK");
  EXPECT_STREQ(toString(HealthLevel::kWarn), "WARN");
  EXPECT_STREQ(toString(HealthLevel::kError), "ERROR");
  EXPECT_STREQ(describeMode(ControlMode::kControl), "flying");
  EXPECT_STREQ(describeMode(ControlMode::kStaleHover), "hover hold");
  EXPECT_STREQ(describeMode(ControlMode::kStaleZero), "zero thrust");
  EXPECT_STREQ(describeMode(ControlMode::kNoOdometry), "no odometry");
}

}  // namespace
}  // namespace npe

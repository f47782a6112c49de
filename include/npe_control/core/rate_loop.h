/// @file rate_loop.h
/// The fixed-rate loop of the two 200 Hz threads (npe_controller's query thread,
/// quadrotor_sim's stepping loop): passes on absolute deadlines of a monotonic clock,
/// start + k period, so the rate does not drift with the work of each pass or with late
/// wake-ups; a pass that ends after the next deadline skips the periods it lost instead of
/// running a burst of late passes to catch up. The clock is a template parameter so that
/// tests drive the loop with a fake one. ROS-free, header-only.
#pragma once

#include <algorithm>
#include <chrono>
#include <thread>

namespace npe {

/// The steady clock, and the thread's sleep on it (the clock the nodes run on).
struct SteadySleepClock {
  using time_point = std::chrono::steady_clock::time_point;
  using duration = std::chrono::steady_clock::duration;
  static time_point now() { return std::chrono::steady_clock::now(); }
  static void sleepUntil(time_point t) { std::this_thread::sleep_until(t); }
};

/// Timing of the passes since the loop started [ms].
struct RateLoopStats {
  long misses = 0;                    ///< passes that ended after the next pass's deadline
  double last_tick_ms = 0.0;          ///< duration of the last finished pass
  double worst_tick_ms = 0.0;         ///< longest pass
  double wakeup_late_ms = 0.0;        ///< how late the current pass woke after its deadline
  double worst_wakeup_late_ms = 0.0;  ///< latest wake-up
};

/// Clock: `time_point`, `duration`, static `now()` and static `sleepUntil(time_point)`.
/// run() and the steps it is made of (start, begin, end) on one thread.
template <class Clock = SteadySleepClock>
class RateLoop {
 public:
  using time_point = typename Clock::time_point;
  using duration = typename Clock::duration;

  /// @param rate_hz passes per second, > 0; the period is 1 / rate_hz rounded down to the
  ///        clock's resolution.
  explicit RateLoop(double rate_hz)
      : period_(
            std::chrono::duration_cast<duration>(std::chrono::duration<double>(1.0 / rate_hz))) {}

  /// Calls pass(woke) at each deadline while keep_going() is true, the first one at once;
  /// `woke` is the clock's time when the pass started. Sleeps between the passes. Neither
  /// argument is copied or stored (no allocation).
  template <class KeepGoing, class Pass>
  void run(KeepGoing&& keep_going, Pass&& pass) {
    start(Clock::now());
    while (keep_going()) {
      const time_point woke = Clock::now();
      begin(woke);
      pass(woke);
      end(Clock::now());
      Clock::sleepUntil(deadline_);
    }
  }

  /// The first deadline is `now`.
  void start(time_point now) { deadline_ = now; }
  /// A pass starts at `woke` (at or after deadline()): records how late.
  void begin(time_point woke) {
    woke_ = woke;
    stats_.wakeup_late_ms = milliseconds(woke - deadline_);
    stats_.worst_wakeup_late_ms = std::max(stats_.worst_wakeup_late_ms, stats_.wakeup_late_ms);
  }
  /// The pass begun last ended at `now`: the next deadline is one period after the last,
  /// or, if `now` is already past that, the first deadline start + k period after `now`
  /// (the lost periods are skipped). Returns true for such a miss.
  bool end(time_point now) {
    stats_.last_tick_ms = milliseconds(now - woke_);
    stats_.worst_tick_ms = std::max(stats_.worst_tick_ms, stats_.last_tick_ms);
    deadline_ += period_;
    if (now <= deadline_) return false;
    ++stats_.misses;
    deadline_ += ((now - deadline_) / period_ + 1) * period_;
    return true;
  }

  time_point deadline() const { return deadline_; }  ///< when the next pass is due
  duration period() const { return period_; }
  const RateLoopStats& stats() const { return stats_; }

 private:
  static double milliseconds(duration d) {
    return std::chrono::duration<double, std::milli>(d).count();
  }

  duration period_;
  time_point deadline_{};
  time_point woke_{};
  RateLoopStats stats_;
};

}  // namespace npe

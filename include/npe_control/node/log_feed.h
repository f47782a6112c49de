/// @file log_feed.h
/// npe_controller's log timer (2 Hz; doc/interfaces.md "npe_controller"): the safe mode the
/// vehicle is in, npe/status and npe/disturbance messages not published, and 10 s after
/// the start, then every 30 s, each publisher's fill-to-publish delay. The query thread
/// leaves its tick's mode and odometry age here (two relaxed stores); the timer turns them
/// into lines, which the node logs (rosconsole throttles them). No ROS master needed.
#pragma once

#include "npe_control/core/supervisor.h"
#include "npe_control/node/realtime_publisher.h"

#include <atomic>
#include <cstdint>
#include <string>

namespace npe {

/// What one RealtimePublisher did so far.
struct PublisherCounts {
  PublishDelayStats delay;
  std::uint64_t skipped = 0, replaced = 0;
};

template <class Msg>
PublisherCounts countsOf(const RealtimePublisher<Msg>& publisher) {
  return {publisher.delayStats(), publisher.skipped(), publisher.replaced()};
}

/// "fill-to-publish: npe/status 20 published, delay mean 35 us max 120 us, 0 skipped, 0
/// replaced; npe/disturbance ..." (also logged at stop()).
std::string publishingSummary(const PublisherCounts& status, const PublisherCounts& disturbance);

class LogFeed {
 public:
  /// The lines of one timer call; a flag says whether its line is due.
  struct Lines {
    bool publishing = false;  ///< publishing_text (INFO)
    bool dropped = false;     ///< dropped_text: more messages not published than warned of
    /// mode_text warns of the safe mode of the last tick; none in ControlMode::kControl
    ControlMode mode = ControlMode::kControl;
    std::string publishing_text, dropped_text, mode_text;
  };

  /// @param supervision the timeouts the mode warnings quote
  explicit LogFeed(const SupervisorSettings& supervision) : supervision_(supervision) {}

  /// Query thread, every tick: no allocation, no lock, no exception.
  void addTick(const TickResult& tick) {
    mode_.store(static_cast<int>(tick.mode), std::memory_order_relaxed);
    odometry_age_s_.store(tick.odometry_age_s, std::memory_order_relaxed);
  }

  /// Log timer, every 0.5 s.
  const Lines& report(const PublisherCounts& status, const PublisherCounts& disturbance);

 private:
  SupervisorSettings supervision_;
  std::atomic<int> mode_{static_cast<int>(ControlMode::kNoOdometry)};  // before the first tick
  std::atomic<double> odometry_age_s_{0.0};
  // Log timer.
  std::uint64_t calls_ = 0;
  std::uint64_t dropped_warned_ = 0;  // skipped + replaced already warned of
  Lines lines_;
};

}  // namespace npe

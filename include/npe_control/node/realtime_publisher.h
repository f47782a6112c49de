/// @file realtime_publisher.h
/// Publishing from the 200 Hz query thread without publishing on it, in the manner of
/// ros_control's realtime_tools::RealtimePublisher: the real-time side fills a preallocated
/// message under a try-lock and raises a flag; a non-real-time thread of this object copies
/// the message out under the lock and calls the publish function (roscpp's publish()
/// serialises, hence allocates, and takes locks) outside it.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <utility>

#include "npe_control/node/realtime_buffer.h"  // setThisThreadFifoPriority

namespace npe {

/// Fill-to-publish delay statistics (fill = the real-time side's tryPublish()).
struct PublishDelayStats {
  std::uint64_t count = 0;  ///< messages published
  double mean_us = 0.0, max_us = 0.0;
};

/// One message type, one publisher thread. Thread rules: tryPublish() on one real-time
/// thread; start(), stop() and the statistics on any other thread.
///
/// - tryPublish(fill): never waits. If the publisher thread holds the lock at that moment
///   (it copies the message out) the message of this call is skipped and counted
///   (skipped()). A message still unpublished when the next one is filled is replaced and
///   counted (replaced()): with a consumer that keeps up neither happens.
/// - The real-time side notifies after unlocking (it never blocks on the condition
///   variable's mutex); the flag is set under the lock, and the publisher thread's wait is
///   timed (`poll`) as well, so a missed notification costs at most one poll period.
/// - The fill writes into the message copied from `prototype` at construction (strings and
///   vectors keep their capacity: `fill` need not allocate); the copy out, which may
///   allocate, is on the publisher thread.
template <class Msg>
class RealtimePublisher {
 public:
  using PublishFn = std::function<void(const Msg&)>;
  using Clock = std::chrono::steady_clock;

  explicit RealtimePublisher(PublishFn publish, const Msg& prototype = Msg(),
                             std::chrono::microseconds poll = std::chrono::milliseconds(5))
      : publish_(std::move(publish)), msg_(prototype), out_(prototype), poll_(poll) {}
  RealtimePublisher(const RealtimePublisher&) = delete;
  RealtimePublisher& operator=(const RealtimePublisher&) = delete;
  ~RealtimePublisher() { stop(); }

  /// Starts the publisher thread (once), under SCHED_FIFO at `fifo_priority` if > 0 (e.g.
  /// one below the real-time thread's, so that a busy machine does not delay the message
  /// by a whole period). Returns "" or why the priority was refused (the thread then runs
  /// with normal scheduling).
  std::string start(int fifo_priority = 0) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (thread_.joinable() || stopping_) return "";
    thread_ = std::thread(&RealtimePublisher::run, this);
    if (fifo_priority <= 0) return "";
    sched_param sp{};
    sp.sched_priority = fifo_priority > 99 ? 99 : fifo_priority;
    const int rc = pthread_setschedparam(thread_.native_handle(), SCHED_FIFO, &sp);
    return rc == 0 ? "" : std::strerror(rc);
  }

  /// Publishes a message still pending, then joins the publisher thread. Idempotent.
  void stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

  /// Real-time side: `fill(Msg&)` writes this tick's message in place. Returns false (message
  /// skipped, fill not called) if the lock is busy. Never waits; allocates only if `fill`
  /// does.
  template <class F>
  bool tryPublish(F&& fill) {
    if (!mutex_.try_lock()) {
      skipped_.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    fill(msg_);
    if (ready_) replaced_.fetch_add(1, std::memory_order_relaxed);
    ready_ = true;
    filled_at_ = Clock::now();
    mutex_.unlock();
    cv_.notify_one();
    return true;
  }

  std::uint64_t skipped() const { return skipped_.load(std::memory_order_relaxed); }
  std::uint64_t replaced() const { return replaced_.load(std::memory_order_relaxed); }

  /// Fill-to-publish delays so far (the time from tryPublish() to the return of the publish
  /// function).
  PublishDelayStats delayStats() const {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    PublishDelayStats s;
    s.count = published_;
    s.mean_us = published_ > 0 ? delay_sum_us_ / static_cast<double>(published_) : 0.0;
    s.max_us = delay_max_us_;
    return s;
  }

  /// Test hook: holds the lock the real-time side try-locks (tryPublish() then skips).
  std::unique_lock<std::mutex> lockForTesting() { return std::unique_lock<std::mutex>(mutex_); }

 private:
  void run() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      cv_.wait_for(lock, poll_, [this] { return ready_ || stopping_; });
      if (ready_) {
        out_ = msg_;
        ready_ = false;
        const Clock::time_point filled_at = filled_at_;
        lock.unlock();
        publish_(out_);
        noteDelay(filled_at, Clock::now());
        lock.lock();
        continue;  // a message filled meanwhile goes out before stopping
      }
      if (stopping_) return;
    }
  }

  void noteDelay(Clock::time_point filled_at, Clock::time_point published_at) {
    const double us = std::chrono::duration<double, std::micro>(published_at - filled_at).count();
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++published_;
    delay_sum_us_ += us;
    if (us > delay_max_us_) delay_max_us_ = us;
  }

  PublishFn publish_;
  Msg msg_;  // filled by the real-time side, under mutex_
  Msg out_;  // the publisher thread's copy, published outside the lock
  std::chrono::microseconds poll_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool ready_ = false, stopping_ = false;  // under mutex_
  Clock::time_point filled_at_;            // under mutex_
  std::thread thread_;
  std::atomic<std::uint64_t> skipped_{0}, replaced_{0};
  mutable std::mutex stats_mutex_;  // the publisher thread and delayStats() only
  std::uint64_t published_ = 0;
  double delay_sum_us_ = 0.0, delay_max_us_ = 0.0;
};

}  // namespace npe

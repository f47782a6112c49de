/// @file realtime_buffer.h
/// Hand-over of small data between a non-real-time thread (ROS callbacks, a marker timer)
/// and the 200 Hz query thread, such that the real-time side never waits.
#pragma once

#include <pthread.h>
#include <sched.h>

#include <atomic>
#include <cstddef>
#include <cstring>
#include <mutex>
#include <string>
#include <utility>

namespace npe {

/// Puts the calling thread under SCHED_FIFO at `priority` (1..99; 0 = leave it alone).
/// Returns "" on success, else the reason (needs root or CAP_SYS_NICE) for a warning: the
/// thread then keeps normal scheduling. Call once, at the start of the thread.
inline std::string setThisThreadFifoPriority(int priority) {
  if (priority <= 0) return "";
  sched_param sp{};
  sp.sched_priority = priority > 99 ? 99 : priority;
  const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
  return rc == 0 ? "" : std::strerror(rc);
}

/// Double buffer in the manner of ros_control's RealtimeBuffer: the non-real-time writer
/// copies into the back slot under a mutex; the real-time reader try-locks it and, if new
/// data is there, swaps the slot pointers. If the writer holds the lock at that moment the
/// reader keeps the previous value for one more tick: it never waits.
///
/// Thread rules: write() on one non-real-time thread at a time (it may block briefly on
/// the lock); readFromRT() on the one real-time thread only. T's copy assignment should
/// not allocate when the sizes match (Eigen fixed-size types, preallocated vectors).
template <class T>
class RealtimeBuffer {
 public:
  /// Both slots start as copies of `initial` (preallocates them).
  explicit RealtimeBuffer(const T& initial = T()) : a_(initial), b_(initial) {}
  RealtimeBuffer(const RealtimeBuffer&) = delete;
  RealtimeBuffer& operator=(const RealtimeBuffer&) = delete;

  /// Non-real-time side: publish a new value (copied).
  void write(const T& value) {
    std::lock_guard<std::mutex> lock(mutex_);
    *back_ = value;
    fresh_ = true;
  }

  /// Non-real-time side: modify the back slot in place (e.g. to avoid a temporary).
  template <class F>
  void update(F&& fill) {
    std::lock_guard<std::mutex> lock(mutex_);
    fill(*back_);
    fresh_ = true;
  }

  /// Real-time side: the newest value that could be taken without waiting. The reference
  /// stays valid (and unchanged) until the next readFromRT(). Never blocks, never allocates.
  /// @param got_new [out, optional] true if a value newer than the last read was taken.
  const T& readFromRT(bool* got_new = nullptr) {
    bool taken = false;
    if (mutex_.try_lock()) {
      if (fresh_) {
        std::swap(front_, back_);
        fresh_ = false;
        taken = true;
      }
      mutex_.unlock();
    }
    if (got_new) *got_new = taken;
    return *front_;
  }

 private:
  T a_, b_;
  T* front_ = &a_;  // read by the real-time thread only
  T* back_ = &b_;   // written under mutex_
  bool fresh_ = false;
  std::mutex mutex_;
};

/// The reverse direction: the real-time thread publishes (try-lock, never waits; if the
/// reader holds the lock the value stays pending and is offered again next time), a
/// non-real-time thread reads a consistent copy.
template <class T>
class RealtimeToNonRtBuffer {
 public:
  explicit RealtimeToNonRtBuffer(const T& initial = T()) : shared_(initial) {}
  RealtimeToNonRtBuffer(const RealtimeToNonRtBuffer&) = delete;
  RealtimeToNonRtBuffer& operator=(const RealtimeToNonRtBuffer&) = delete;

  /// Real-time side: try to copy `value` in. Returns false (nothing written) if the reader
  /// holds the lock. Never blocks; allocation only if T's assignment needs it.
  bool tryWriteFromRT(const T& value) {
    if (!mutex_.try_lock()) return false;
    shared_ = value;
    fresh_ = true;
    mutex_.unlock();
    return true;
  }

  /// Non-real-time side: copies the value into `out` if it changed since the last read.
  bool readIfNew(T& out) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!fresh_) return false;
    out = shared_;
    fresh_ = false;
    return true;
  }

 private:
  T shared_;
  bool fresh_ = false;
  std::mutex mutex_;
};

/// Lock-free single-producer single-consumer ring of fixed capacity (for the flown path:
/// the query thread pushes, the marker timer pops). push() drops the sample when full.
template <class T, std::size_t Capacity>
class SpscRing {
 public:
  /// Producer side. Real-time safe. Returns false if the ring is full (sample dropped).
  bool push(const T& value) {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    const std::size_t next = (head + 1) % Capacity;
    if (next == tail_.load(std::memory_order_acquire)) return false;
    data_[head] = value;
    head_.store(next, std::memory_order_release);
    return true;
  }
  /// Consumer side. Returns false if empty.
  bool pop(T& value) {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_.load(std::memory_order_acquire)) return false;
    value = data_[tail];
    tail_.store((tail + 1) % Capacity, std::memory_order_release);
    return true;
  }

 private:
  T data_[Capacity];
  std::atomic<std::size_t> head_{0}, tail_{0};
};

}  // namespace npe

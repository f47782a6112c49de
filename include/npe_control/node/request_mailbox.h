/// @file request_mailbox.h
/// One request at a time from a service callback to the query thread, carried out between
/// two of its ticks (npe_controller's npe/save_table, npe/clear_table, npe/reset_observer).
/// The caller polls for the answer, so the query thread never waits on a service; a request
/// that is not answered in time is withdrawn.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <string>
#include <thread>

namespace npe {

class RequestMailbox {
 public:
  /// Caller side (callers are served one at a time). Posts `request` (!= 0) and polls
  /// every millisecond until the query thread answered it; after `timeout`, or once `alive`
  /// is false, withdraws it instead. Returns true with the answer in ok and text, false
  /// if the request was withdrawn unanswered.
  bool call(int request, std::chrono::milliseconds timeout, const std::atomic<bool>& alive,
            bool& ok, std::string& text) {
    std::lock_guard<std::mutex> lock(call_mutex_);
    request_.store(request, std::memory_order_release);
    const auto give_up = std::chrono::steady_clock::now() + timeout;
    while (request_.load(std::memory_order_acquire) != 0) {
      if (std::chrono::steady_clock::now() > give_up || !alive.load()) {
        int expected = request;
        if (request_.compare_exchange_strong(expected, 0)) return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ok = ok_.load(std::memory_order_acquire);
    text = text_;
    return true;
  }

  /// Query thread: the pending request, 0 if there is none.
  int pending() const { return request_.load(std::memory_order_acquire); }
  /// Query thread: the answer to the pending request (text cut to 255 characters). No
  /// allocation.
  void answer(bool ok, const char* text) {
    const int request = pending();
    std::snprintf(text_, sizeof(text_), "%s", text);
    ok_.store(ok, std::memory_order_release);
    int expected = request;
    request_.compare_exchange_strong(expected, 0, std::memory_order_acq_rel);
  }

 private:
  std::mutex call_mutex_;
  std::atomic<int> request_{0};
  std::atomic<bool> ok_{false};
  char text_[256] = {0};
};

}  // namespace npe

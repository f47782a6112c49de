#include "npe_control/core/table_saver.h"

#include "npe_control/core/table_file.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>

namespace npe {

TableSaver::TableSaver(const MpcProblem& problem, int capacity) : problem_(problem) {
  const std::size_t n = static_cast<std::size_t>(std::max(1, capacity)) + 1;
  retired_.reserve(2 * n);
  to_free_.reserve(2 * n);
  snapshot_.reserve(n);
  importances_.reserve(n);
  thread_ = std::thread([this] { run(); });
}

TableSaver::~TableSaver() {
  stop_.store(true, std::memory_order_release);
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

bool TableSaver::startSave(const ControllerTable& table, const char* path) {
  if (busy() || path == nullptr || path[0] == '\0') return false;
  const std::size_t len = std::strlen(path);
  if (len >= sizeof(path_)) return false;
  if (table.size() > static_cast<int>(snapshot_.capacity())) return false;
  std::memcpy(path_, path, len + 1);
  snapshot_.clear();
  importances_.clear();
  for (const auto& e : table.elements()) {
    snapshot_.push_back(e.get());
    importances_.push_back(e->last_used_s);
  }
  next_id_ = table.nextId();
  save_requested_ = true;
  result_pending_ = false;
  // The retired elements are not in the table, so not in the snapshot: freed with it.
  to_free_.swap(retired_);
  busy_.store(true, std::memory_order_release);
  wake_.notify_one();
  return true;
}

bool TableSaver::takeResult(bool& ok, char* message, std::size_t size) {
  if (busy() || !result_pending_) return false;
  result_pending_ = false;
  ok = result_ok_;
  std::snprintf(message, size, "%s", result_);
  return true;
}

void TableSaver::retire(ControllerTable::ElementPtr element) {
  if (element) retired_.push_back(std::move(element));
}

void TableSaver::poll() {
  if (retired_.empty() || busy()) return;
  to_free_.swap(retired_);
  save_requested_ = false;
  busy_.store(true, std::memory_order_release);
  wake_.notify_one();
}

void TableSaver::waitIdle() const {
  while (busy()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

void TableSaver::run() {
  while (true) {
    {
      std::unique_lock<std::mutex> lock(wake_mutex_);
      // The query thread notifies without the mutex (it never waits for it): a missed
      // wake-up costs at most the 5 ms of the timed wait.
      wake_.wait_for(lock, std::chrono::milliseconds(5), [this] {
        return busy_.load(std::memory_order_acquire) || stop_.load(std::memory_order_acquire);
      });
    }
    const bool stopping = stop_.load(std::memory_order_acquire);
    if (busy_.load(std::memory_order_acquire)) {
      freed_ += static_cast<long>(to_free_.size());
      to_free_.clear();  // frees; keeps the capacity
      if (save_requested_) {
        std::string error;
        const std::string path(path_);
        result_ok_ = saveElements(path, snapshot_, next_id_, problem_, &error, &importances_);
        if (result_ok_)
          std::snprintf(result_, sizeof(result_), "saved %zu elements to %s", snapshot_.size(),
                        path_);
        else
          std::snprintf(result_, sizeof(result_), "%s", error.c_str());
        result_pending_ = true;
        save_requested_ = false;
        ++saves_done_;
      }
      busy_.store(false, std::memory_order_release);
    }
    if (stopping) break;
  }
}

}  // namespace npe

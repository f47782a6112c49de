/// @file table_saver.h
/// Table saves and element frees off the query thread. The query thread takes a snapshot
/// (element pointers, importances, the next id: copies into preallocated arrays) and the
/// saver thread writes it (table_file.h's atomic save). Elements the table drops (evicted,
/// cleared) are retired here and freed on the saver thread, never while a save that may
/// read them runs. The query-thread side never allocates, locks or waits.
#pragma once

#include "npe_control/core/controller_table.h"

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

namespace npe {

class TableSaver {
 public:
  /// `capacity`: the table's maximum size (the snapshot and the retired elements are
  /// preallocated for it).
  TableSaver(const MpcProblem& problem, int capacity);
  ~TableSaver();  ///< a save in progress finishes first; retired elements are freed
  TableSaver(const TableSaver&) = delete;
  TableSaver& operator=(const TableSaver&) = delete;

  /// Query thread: snapshots `table` and starts writing it to `path` on the saver thread.
  /// False (nothing started) if a save or a free is still running, or the path is empty or
  /// longer than 4095 bytes. Real-time safe.
  bool startSave(const ControllerTable& table, const char* path);
  /// Query thread: true once per finished save, with its outcome: ok, and a one-line
  /// message ("saved N elements to PATH" or the reason it failed). Real-time safe.
  bool takeResult(bool& ok, char* message, std::size_t size);
  /// Query thread: whether the saver thread is working (a save or a free).
  bool busy() const { return busy_.load(std::memory_order_acquire); }
  /// Query thread: takes ownership of an element the table dropped; it is freed on the
  /// saver thread (after the save that may read it, if one runs). Real-time safe while
  /// fewer than the capacity's worth wait (then the wait list grows: allocation).
  void retire(ControllerTable::ElementPtr element);
  /// Query thread: hands the retired elements to the saver thread if it is idle. Call once
  /// a tick. Real-time safe.
  void poll();
  /// Not real-time: waits until the saver thread is idle (a synchronous save must not
  /// write the same temporary file as a background one).
  void waitIdle() const;
  /// Saves finished and elements freed on the saver thread (tests).
  long savesDone() const { return saves_done_.load(); }
  long freed() const { return freed_.load(); }

 private:
  void run();

  const MpcProblem& problem_;
  // Query thread only.
  std::vector<ControllerTable::ElementPtr> retired_;
  // Written by the query thread while idle, read by the saver while busy.
  std::vector<const TableElement*> snapshot_;
  std::vector<double> importances_;
  std::uint32_t next_id_ = 1;
  char path_[4096] = {0};
  bool save_requested_ = false;
  std::vector<ControllerTable::ElementPtr> to_free_;
  // Written by the saver while busy, read by the query thread once idle.
  bool result_ok_ = false;
  bool result_pending_ = false;
  char result_[256] = {0};

  std::atomic<bool> busy_{false}, stop_{false};
  std::atomic<long> saves_done_{0}, freed_{0};
  mutable std::mutex wake_mutex_;  // only the saver thread holds it to wait (and waitIdle)
  mutable std::condition_variable wake_;
  std::thread thread_;
};

}  // namespace npe

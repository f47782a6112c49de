/// @file service_requests.h
/// npe_controller's services npe/save_table, npe/clear_table and npe/reset_observer
/// (doc/interfaces.md "npe_controller"): the service callback asks, the query thread carries
/// the request out between two ticks (RequestMailbox), then the callback answers. A save
/// is written on the table saver's thread (core/table_saver.h) and answered once it has
/// finished. Also the table files before start and after stop (table_in, table_out). No ROS
/// master needed (std_srvs/Trigger's two fields are the answer).
#pragma once

#include "npe_control/core/supervisor.h"
#include "npe_control/node/request_mailbox.h"

#include <atomic>
#include <functional>
#include <string>

namespace npe {

/// RequestMailbox's values (kNone: nothing pending).
enum class ServiceRequest : int { kNone = 0, kSave = 1, kClear = 2, kResetObserver = 3 };

class ServiceRequests {
 public:
  /// @param supervisor the query thread's: its controller's table (npe), its observer
  /// @param controller the controller's name, for the answer that it has no table
  /// @param table_out the file npe/save_table writes ("": every save is refused)
  /// @param table_cleared called on the query thread after a clear (must not allocate)
  ServiceRequests(Supervisor& supervisor, const std::string& controller,
                  const std::string& table_out, std::function<void()> table_cleared);

  /// Service callback: a request the controller cannot serve is refused at once; the others
  /// wait for the query thread's answer up to 10 s, or while `alive`. Returns whether the
  /// request succeeded; `message` says what was done or why not.
  bool call(ServiceRequest request, const std::atomic<bool>& alive, std::string& message);

  /// Query thread, after each tick: carries out the pending request, if any, and takes the
  /// result of a background save. Never waits, never allocates, never throws.
  void serve();

  /// Before the query thread starts: loads `table_in` into the table (npe only). Returns
  /// whether it did; `line` says what was loaded, or why the table starts empty.
  bool loadTable(const std::string& table_in, std::string& line);
  /// After the query thread and the worker stopped (it waits for the file): saves the table
  /// to table_out (npe only). Returns whether it did; `line` says what was saved, or why not.
  bool saveTable(std::string& line);

 private:
  Supervisor& supervisor_;
  NpeScheduler* npe_;  // nullptr: the controller has no table
  std::string controller_, table_out_;
  std::function<void()> table_cleared_;
  RequestMailbox mailbox_;
  bool save_running_ = false;  // query thread: a background save started
};

}  // namespace npe

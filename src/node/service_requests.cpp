#include "npe_control/node/service_requests.h"

#include "npe_control/core/controller.h"

#include <chrono>
#include <cstdio>
#include <utility>

namespace npe {

ServiceRequests::ServiceRequests(Supervisor& supervisor, const std::string& controller,
                                 const std::string& table_out, std::function<void()> table_cleared)
    : supervisor_(supervisor),
      npe_(supervisor.controller().scheduler()),
      controller_(controller),
      table_out_(table_out),
      table_cleared_(std::move(table_cleared)) {}

bool ServiceRequests::call(ServiceRequest request, const std::atomic<bool>& alive,
                           std::string& message) {
  bool ok = false;
  if (request == ServiceRequest::kSave && table_out_.empty())
    message = "parameter table_out is empty: nowhere to save";
  else if (!npe_ && request != ServiceRequest::kResetObserver)  // every controller has one
    message = "controller " + controller_ + " has no table";
  else if (!mailbox_.call(static_cast<int>(request), std::chrono::seconds(10), alive, ok, message))
    message = "the query thread did not answer within 10 s";
  return ok;
}

void ServiceRequests::serve() {
  const auto request = static_cast<ServiceRequest>(mailbox_.pending());
  // A background save answers the request that started it once it has finished; a
  // request withdrawn meanwhile (the caller gave up) leaves the result unread until now.
  char text[256];
  bool saved_ok = false;
  const bool save_finished = save_running_ && npe_->takeSaveResult(saved_ok, text, sizeof(text));
  if (save_finished) save_running_ = false;
  if (request == ServiceRequest::kNone) return;
  if (request == ServiceRequest::kSave) {
    if (save_finished) {
      mailbox_.answer(saved_ok, text);
    } else if (!save_running_) {
      // The snapshot is taken here; the file is written on the saver thread.
      save_running_ = npe_->requestSave(table_out_.c_str());
      if (!save_running_) mailbox_.answer(false, "a save or a free of elements is still running");
    }
  } else if (request == ServiceRequest::kClear) {
    const int n = npe_->table().size();
    npe_->clearTable();
    table_cleared_();
    std::snprintf(text, sizeof(text), "cleared %d elements", n);
    mailbox_.answer(true, text);
  } else if (request == ServiceRequest::kResetObserver) {
    supervisor_.observer().reset();  // zero estimate; the next tick's update initialises it
    mailbox_.answer(true, supervisor_.observer().enabled()
                              ? "disturbance estimate reset to zero"
                              : "disturbance estimate reset (the observer is disabled)");
  }
}

bool ServiceRequests::loadTable(const std::string& table_in, std::string& line) {
  std::string why;
  if (npe_ && npe_->loadTable(table_in, &why)) {
    line = "loaded " + std::to_string(npe_->table().size()) + " table elements from " + table_in;
    return true;
  }
  line = "table_in " + table_in + " refused (" + (npe_ ? why : "no table") +
         "): starting with an empty table";
  return false;
}

bool ServiceRequests::saveTable(std::string& line) {
  std::string why;
  if (npe_ && npe_->saveTable(table_out_, &why)) {
    line = "saved " + std::to_string(npe_->table().size()) + " table elements to " + table_out_;
    return true;
  }
  line = "could not save the table to " + table_out_ + ": " + (npe_ ? why : "no table");
  return false;
}

}  // namespace npe

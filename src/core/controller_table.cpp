#include "npe_control/core/controller_table.h"

#include <algorithm>

namespace npe {

ControllerTable::ControllerTable(const MpcProblem& problem, int max_size)
    : problem_(problem), max_size_(std::max(1, max_size)), checker_(problem) {
  order_.reserve(max_size_ + 1);
}

QueryResult ControllerTable::query(const Vector12& x0,
                                   const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                   double now_s) {
  QueryResult res;
  const int n = size();
  for (int i = 0; i < n; ++i) {
    TableElement& e = *order_[i];
    ++res.checked;
    checker_.theta(e, x0, refs, d);
    if (!checker_.linearTest(e, res.last_report)) continue;
    ++res.nonlinear_checked;
    if (!checker_.nonlinearTest(e, x0, refs, d, res.last_report)) continue;
    res.found = true;
    res.id = e.id;
    res.position = i;
    res.u = checker_.control(e);
    e.last_used_s = now_s;
    // Move to the front, keeping the others' order (pointer moves only).
    std::rotate(order_.begin(), order_.begin() + i, order_.begin() + i + 1);
    return res;
  }
  return res;
}

bool ControllerTable::validAt(const TableElement& e, const Vector12& x0,
                              const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d) {
  KktReport report;
  return checker_.check(e, x0, refs, d, report);
}

ControllerTable::ElementPtr ControllerTable::insert(ElementPtr element, double now_s) {
  ElementPtr evicted;
  if (!element) return evicted;
  if (size() >= max_size_) {
    evicted = std::move(order_.back());
    order_.pop_back();
    ++evictions_;
  }
  if (element->id == 0) element->id = next_id_;
  next_id_ = std::max(next_id_, element->id + 1);
  element->last_used_s = now_s;
  order_.insert(order_.begin(), std::move(element));
  return evicted;
}

void ControllerTable::moveToBack(int position) {
  if (position < 0 || position >= size()) return;
  std::rotate(order_.begin() + position, order_.begin() + position + 1, order_.end());
}

std::vector<ControllerTable::ElementPtr> ControllerTable::clear() {
  std::vector<ElementPtr> out;
  out.swap(order_);
  order_.reserve(max_size_ + 1);
  return out;
}

}  // namespace npe

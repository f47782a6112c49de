/// @file controller_table.h
/// The table M of learned elements (Alg. 1, 2): queried in importance (last-used) order,
/// the first valid element wins and moves to the front; bounded size with LRU eviction.
#pragma once

#include "npe_control/core/local_law.h"
#include "npe_control/core/validity.h"

#include <memory>
#include <vector>

namespace npe {

/// Result of one query.
struct QueryResult {
  bool found = false;
  std::uint32_t id = 0;       ///< id of the element used (0 if none)
  int position = -1;          ///< its position in LRU order before the query
  int checked = 0;            ///< elements checked
  int nonlinear_checked = 0;  ///< elements that reached the nonlinear test
  Vector4 u = Vector4::Zero();
  KktReport last_report;  ///< report of the last element checked
};

/// Owned by the query thread (not thread-safe). query() and insert() do not allocate:
/// the order array is reserved for max_size elements at construction; an evicted element
/// is returned to the caller, who frees it off the real-time path.
class ControllerTable {
 public:
  using ElementPtr = std::unique_ptr<TableElement>;

  ControllerTable(const MpcProblem& problem, int max_size);

  /// Alg. 1 lines 7-15 at time now_s under the disturbance estimate d. On success the
  /// element's importance becomes now_s and it moves to the front. Real-time safe.
  QueryResult query(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                    const Vector6& d, double now_s);

  /// Whether `e` passes both validity tests at (x0, refs, d), without using it (no reordering,
  /// no importance change). Real-time safe.
  bool validAt(const TableElement& e, const Vector12& x0,
               const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d);

  /// Alg. 2 lines 5-8: adds `element` at the front with importance now_s (and a fresh id
  /// if its id is 0). If the table is full, the least recently used element is evicted and
  /// returned (nullptr otherwise). Real-time safe (no allocation).
  ElementPtr insert(ElementPtr element, double now_s);

  /// Moves the element at `position` to the back of the LRU order (benchmarks and tests
  /// that need a hit at the back). Real-time safe.
  void moveToBack(int position);

  /// Removes every element (returns them for freeing off the real-time path).
  std::vector<ElementPtr> clear();

  int size() const { return static_cast<int>(order_.size()); }
  int maxSize() const { return max_size_; }
  /// The checker of the last query (its theta and the tested element's inputs).
  const ValidityChecker& checker() const { return checker_; }
  long evictions() const { return evictions_; }
  /// Elements in LRU order (front = most recently used).
  const std::vector<ElementPtr>& elements() const { return order_; }
  std::uint32_t nextId() const { return next_id_; }
  void setNextId(std::uint32_t id) { next_id_ = id; }

 private:
  const MpcProblem& problem_;
  int max_size_;
  std::vector<ElementPtr> order_;
  ValidityChecker checker_;
  std::uint32_t next_id_ = 1;
  long evictions_ = 0;
};

}  // namespace npe

/// @file controller_table.h
/// The table M of learned elements (Alg. 1, 2): queried in importance (last-used) order,
/// the first valid element wins and moves to the front; bounded size with LRU eviction.
/// Rejection bounds make a query's cost nearly independent of the table's size (see query()).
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
  int checked = 0;            ///< elements whose linear test ran
  int skipped = 0;            ///< elements passed over by their rejection bound
  int retested = 0;           ///< elements rejected again by their rejecting quantity alone
  int nonlinear_checked = 0;  ///< elements that reached the nonlinear test
  /// Elements the query looked at: each was skipped, retested or checked (one of the three).
  int examined() const { return checked + skipped + retested; }
  /// Elements tested ahead of the LRU order as successors of the last tick's failing element
  /// (TableSettings::successor_links), and whether one of them serves.
  int successor_tests = 0;
  bool successor = false;
  bool exact_search = false;  ///< the scan went on past a valid element (exact_stationarity)
  /// The search for an exact element reached the table's end (this tick or, resumed, over
  /// the last ticks) and found none: only then is a new NLP at this point worth solving.
  bool exact_search_done = false;
  Vector4 u = Vector4::Zero();
  KktReport last_report;  ///< report of the last element checked
  /// No element valid, and one nearly so (ValiditySettings::near_eps): the best of those
  /// (lowest stationarity ratio), its id and command.
  bool near = false;
  std::uint32_t near_id = 0;
  double near_stationarity = 0.0;
  Vector4 near_u = Vector4::Zero();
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
  ///
  /// Rejection bounds (not in the paper): an element whose linear test rejected it at theta_a
  /// on a quantity q (affine in theta) keeps failing while |theta - theta_a| < reach
  /// (KktReport::reject_reach). theta - theta_a is the same vector for every element (the
  /// query points' difference), and the path length P of the query points (sum of |theta|
  /// steps from tick to tick, less the part that moves x0's and every reference's position
  /// by one vector, which no tested quantity sees) bounds it: |theta - theta_a| <= P - P_a
  /// in the quantity's terms. So each element keeps
  /// one number, P_a + reach, and is passed over, unevaluated, while P is below it: a reject
  /// the full test would also make (the decisions are the full scan's; a yaw step across
  /// +-pi of an element's nominal yaw, where no element is valid, could only reject more).
  /// When the bound runs out, the rejecting quantity alone is evaluated again (q = g' p + b in
  /// the query point's coordinates p, g and b kept in a contiguous pool, one dot product: a
  /// multiplier's row of L, an input's of K, a state row's slack gradient through the
  /// element's recursion, ValidityChecker::slackGradient): still failing, it renews the
  /// bound; else the full tests run. Elements rejected by the nonlinear test, and passing
  /// ones, are evaluated every query.
  ///
  /// Successor links (TableSettings::successor_links, not in the paper): when the element that
  /// served the last query fails, the elements that served after it the last times it failed
  /// are tested next, ahead of the LRU order; the first of them valid serves. The links are
  /// learnt from the query's own hand-overs (also across a run of misses) and dropped with
  /// their element. They change which valid element serves where several are, never whether
  /// one is valid.
  ///
  /// With `exact_stationarity` > 0, a first valid element whose stationarity ratio is above
  /// it serves only until a later element is found valid with a ratio at or below it: that
  /// one serves instead (both pass the tests; the later one is the better law here, e.g. an
  /// element learnt at this hold point on an earlier flight, found without solving the NLP
  /// again). The search costs at most kSearchBudget linear tests' worth per tick and resumes
  /// on the next tick while the same element serves (QueryResult::exact_search_done).
  QueryResult query(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                    const Vector6& d, double now_s, double exact_stationarity = 0.0);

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
  /// Removes every element, handing each to sink(ElementPtr). No allocation.
  template <class Sink>
  void clear(Sink&& sink) {
    for (auto& e : order_) sink(std::move(e));
    order_.clear();
    reject_until_.clear();
    for (int s : slot_) freeSlot(s);
    slot_.clear();
    search_for_ = 0;
    server_slot_ = left_slot_ = -1;
  }

  int size() const { return static_cast<int>(order_.size()); }
  int maxSize() const { return max_size_; }
  /// The checker of the last query (its theta and the tested element's inputs).
  const ValidityChecker& checker() const { return checker_; }
  /// The law's inputs U* + Ubar(theta) (4N) of the last query's nearly valid element.
  const Eigen::VectorXd& nearInputs() const { return near_U_; }
  long evictions() const { return evictions_; }
  /// Path length of the query points so far (|.|_2 in theta's coordinates).
  double pathLength() const { return path_; }
  /// Elements in LRU order (front = most recently used).
  const std::vector<ElementPtr>& elements() const { return order_; }
  std::uint32_t nextId() const { return next_id_; }
  void setNextId(std::uint32_t id) { next_id_ = id; }

 private:
  const MpcProblem& problem_;
  Eigen::VectorXd near_U_;  // inputs of QueryResult::near's element
  int max_size_;
  /// The exact search's work per tick, in linear tests (a nonlinear test counts
  /// kNonlinearCost: it costs about that many): about 10 us.
  static constexpr int kSearchBudget = 12, kNonlinearCost = 4;
  enum class Visit { kRejected, kValid };
  /// The tests of the element at position i, one nextCandidate() returned (its retest, then the
  /// linear and the nonlinear test), counted in res; res.last_report is the last test's.
  Visit visit(int i, const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
              const Vector6& d, QueryResult& res);
  /// The first position >= from that its rejection bound does not pass over (size() if
  /// none); the ones passed over are counted in res.skipped.
  int nextCandidate(int from, QueryResult& res) const;
  /// Makes the element at res.position the served one (importance, front). Returns res.
  QueryResult use(QueryResult& res, double now_s);
  /// Tests the successors of left_slot_ at positions after `after` (skipping the ones their
  /// bound passes over); the position of the first valid one, or -1 (the rejected ones'
  /// positions are kept in successor_rejected_). A valid one whose stationarity ratio is above
  /// exact_stationarity (> 0) is not taken: the scan finds it again in its turn.
  int testSuccessors(int after, const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                     const Vector6& d, double exact_stationarity, QueryResult& res);
  bool successorRejected(int position) const {
    for (int h = 0; h < successor_rejected_count_; ++h)
      if (successor_rejected_[h] == position) return true;
    return false;
  }
  /// Returns slot s to the free list; links to it are stale from then on (its generation).
  void freeSlot(int s) {
    ++slot_gen_[s];
    free_slots_.push_back(s);
  }
  /// Adds the step from the last query point to (x0, refs, d) to path_ (the first query,
  /// or one after a non-finite point, drops every bound instead), and sets point_.
  void advancePath(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                   const Vector6& d);
  /// The rejecting quantity of slot s evaluated at point_ (false: not armed, or a yaw entry
  /// of theta would wrap); q and its rounding allowance.
  bool retest(int s, double& q, double& allowance) const;
  /// Keeps the quantity that rejected `e` (in slot s) at point_ for retest().
  void arm(int s, const TableElement& e, const KktReport& report);

  std::vector<ElementPtr> order_;
  /// Per element, in order_'s order: the path length up to which it is known to be rejected,
  /// and its slot in the retest pool.
  std::vector<double> reject_until_;
  std::vector<int> slot_;
  std::vector<int> free_slots_;
  /// Successor links, links_ per slot, most recent first: a slot and its generation then
  /// (slot_gen_, bumped when a slot is freed); -1: none.
  int links_ = 0;
  std::vector<int> succ_slot_;
  std::vector<std::uint32_t> succ_gen_, slot_gen_;
  int server_slot_ = -1;  ///< slot of the element that served the last query (-1: a miss)
  int left_slot_ = -1;    ///< slot of the last server that failed, until a successor serves
  std::uint32_t left_gen_ = 0;
  static constexpr int kMaxLinks = 4;
  /// Positions searched for the last tick's server (it is behind the front only by the
  /// elements inserted since).
  static constexpr int kServerSearch = 8;
  int successor_rejected_[kMaxLinks] = {-1, -1, -1, -1};  ///< this query's rejected successors
  int successor_rejected_count_ = 0;
  /// Retest pool, per slot: the quantity's gradient g (a row of K or L, or a state row's slack
  /// gradient; lawThetaSize, float), q = g' lawTheta(p) + b, its tolerance and its gradient's
  /// norm in theta (lawRowNorm), whether armed, the element's nominal yaws (pool_yaw_).
  std::vector<float> pool_g_;
  std::vector<double> pool_yaw_;  ///< per slot: y*_0 (x0's yaw) and max_k |y*_k - y*_0|
  std::vector<double> pool_b_, pool_tol_, pool_norm_;
  /// A state row's g is its slack's gradient rounded to float: q's error from that is at most
  /// pool_gerr_ (|p| + |p at arming|); pool_gerr_at_ is its second term. 0 for rows of K, L.
  std::vector<double> pool_gerr_, pool_gerr_at_;
  std::vector<double> slack_g_;  ///< arm(): a state row's gradient in double (lawThetaSize)
  std::vector<char> pool_armed_;
  std::vector<char> pinned_;
  Eigen::VectorXd point_;  ///< the query point p in theta's coordinates (nominal 0)
  double point_norm_ = 0.0;
  /// lawTheta(point_): no x0 position, the reference positions less it (small entries), and
  /// in float.
  Eigen::VectorXd point_law_;
  std::vector<float> point_f_;
  double point_f_norm_ = 0.0;
  double yaw_spread_ = 0.0;  ///< max_k |reference yaw k - x0's yaw| of the point
  bool point_valid_ = false;
  double path_ = 0.0;
  std::uint32_t search_for_ = 0;  ///< the front element an unfinished exact search serves
  int search_from_ = 0;           ///< where that search resumes
  bool has_last_point_ = false;
  Vector12 last_x0_;
  Vector6 last_d_;
  Eigen::VectorXd last_refs_;  ///< theta's reference entries of the last query point (7 N)
  Eigen::VectorXd step_;       ///< theta-sized workspace
  ValidityChecker checker_;
  std::uint32_t next_id_ = 1;
  long evictions_ = 0;
};

}  // namespace npe

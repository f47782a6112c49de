#include "npe_control/core/controller_table.h"

#include "npe_control/core/float_dot.h"

#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <limits>

namespace npe {

ControllerTable::ControllerTable(const MpcProblem& problem, int max_size)
    : problem_(problem),
      max_size_(std::max(1, max_size)),
      last_refs_(Eigen::VectorXd::Zero(kRefPerStep * problem.horizon())),
      step_(Eigen::VectorXd::Zero(thetaSize(problem.horizon()))),
      checker_(problem) {
  order_.reserve(max_size_ + 1);
  reject_until_.reserve(max_size_ + 1);
  slot_.reserve(max_size_ + 1);
  const int slots = max_size_ + 1, nt = thetaSize(problem.horizon());
  const int nl = lawThetaSize(problem.horizon());
  for (int s = slots - 1; s >= 0; --s) free_slots_.push_back(s);
  pool_g_.assign(static_cast<std::size_t>(slots) * nl, 0.0f);
  pool_yaw_.assign(2 * static_cast<std::size_t>(slots), 0.0);
  pool_b_.assign(slots, 0.0);
  pool_tol_.assign(slots, 0.0);
  pool_norm_.assign(slots, 0.0);
  pool_gerr_.assign(slots, 0.0);
  pool_gerr_at_.assign(slots, 0.0);
  slack_g_.assign(nl, 0.0);
  point_law_ = Eigen::VectorXd::Zero(nl);
  point_f_.assign(nl, 0.0f);
  pool_armed_.assign(slots, 0);
  links_ = std::min(std::max(problem.settings().table.successor_links, 0), kMaxLinks);
  succ_slot_.assign(static_cast<std::size_t>(slots) * links_, -1);
  succ_gen_.assign(succ_slot_.size(), 0);
  slot_gen_.assign(slots, 0);
  pinned_.assign(problem.numInputs(), 0);
  point_ = Eigen::VectorXd::Zero(nt);
  near_U_ = problem.UHover();
}

namespace {

// sum_j a[j] b[j] in float (four accumulators of four lanes): the retest's dot product, whose
// rounding its allowance covers (|error| <= 2e-6 |a| |b| for n <= 128).
float floatDotFloat(const float* a, const float* b, int n) {
  int j = 0;
#if defined(__SSE2__)
  __m128 s0 = _mm_setzero_ps(), s1 = _mm_setzero_ps(), s2 = _mm_setzero_ps(), s3 = _mm_setzero_ps();
  for (; j + 16 <= n; j += 16) {
    s0 = _mm_add_ps(s0, _mm_mul_ps(_mm_loadu_ps(a + j), _mm_loadu_ps(b + j)));
    s1 = _mm_add_ps(s1, _mm_mul_ps(_mm_loadu_ps(a + j + 4), _mm_loadu_ps(b + j + 4)));
    s2 = _mm_add_ps(s2, _mm_mul_ps(_mm_loadu_ps(a + j + 8), _mm_loadu_ps(b + j + 8)));
    s3 = _mm_add_ps(s3, _mm_mul_ps(_mm_loadu_ps(a + j + 12), _mm_loadu_ps(b + j + 12)));
  }
  for (; j + 4 <= n; j += 4)
    s0 = _mm_add_ps(s0, _mm_mul_ps(_mm_loadu_ps(a + j), _mm_loadu_ps(b + j)));
  alignas(16) float lanes[4];
  _mm_store_ps(lanes, _mm_add_ps(_mm_add_ps(s0, s1), _mm_add_ps(s2, s3)));
  float r = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
#else
  float r = 0.0f;
#endif
  for (; j < n; ++j) r += a[j] * b[j];
  return r;
}

}  // namespace

bool ControllerTable::retest(int s, double& q, double& allowance) const {
  if (!pool_armed_[s] || !point_valid_) return false;
  const int nl = static_cast<int>(point_law_.size());
  // theta = p - p* entry by entry unless a yaw entry wraps: then the affine form is off by
  // 2 pi times its coefficient, and the full test decides. |y_k - y*_k| <= |y_0 - y*_0| +
  // (the point's yaw spread about y_0) + (the element's about y*_0) bounds every entry.
  const double* yaw = pool_yaw_.data() + 2 * static_cast<std::size_t>(s);
  if (std::fabs(point_[kYaw] - yaw[0]) + yaw_spread_ + yaw[1] >= M_PI - 1e-4) return false;
  // g' lawTheta(p): the point's reference positions less x0's are small entries, fine in
  // float.
  q = static_cast<double>(
          floatDotFloat(pool_g_.data() + static_cast<std::size_t>(s) * nl, point_f_.data(), nl)) +
      pool_b_[s];
  allowance = 2e-6 * pool_norm_[s] * point_f_norm_ +
              1e-9 * (1.0 + std::fabs(q) + pool_norm_[s] * point_norm_) +
              (pool_gerr_[s] * point_norm_ + pool_gerr_at_[s]);
  return true;
}

void ControllerTable::arm(int s, const TableElement& e, const KktReport& report) {
  pool_armed_[s] = 0;
  if (!point_valid_ || report.result == CheckResult::kNonFinite ||
      report.result == CheckResult::kMismatch)
    return;
  const ValiditySettings& v = problem_.settings().validity;
  const int ns = problem_.numStateRows(), n = problem_.numInputs(), nt = e.thetaSize();
  if (nt != point_.size()) return;
  const int nl = static_cast<int>(point_law_.size());
  float* g = pool_g_.data() + static_cast<std::size_t>(s) * nl;
  double sign = 1.0, gerr = 0.0;
  if (report.result == CheckResult::kNegativeMultiplier) {
    const auto it = std::find(e.active.begin(), e.active.end(), report.row);
    if (it == e.active.end()) return;
    const auto i = static_cast<Eigen::Index>(it - e.active.begin());
    std::copy(e.L.row(i).data(), e.L.row(i).data() + nl, g);
    pool_tol_[s] = v.tol_dual;
  } else if (report.result == CheckResult::kNegativeSlack && report.row >= ns &&
             report.row < ns + 2 * n) {
    // Input j's slack to its upper bound (u_max - U - Ubar: -K's row) or lower (+K's row).
    const bool upper = report.row < ns + n;
    const int j = upper ? report.row - ns : report.row - ns - n;
    pinnedInputs(e, ns, pinned_);
    if (pinned_[j]) return;  // constant: its reach is infinite already
    int row = 0;
    for (int i = 0; i < j; ++i) row += !pinned_[i];
    std::copy(e.K.row(row).data(), e.K.row(row).data() + nl, g);
    sign = upper ? -1.0 : 1.0;
    pool_tol_[s] = v.tol_primal;
  } else if (report.result == CheckResult::kNegativeSlack && report.row >= 0 && report.row < ns) {
    // A state row's slack, affine in lawTheta through the element's recursion: its gradient
    // rounded to float, whose error (<= 2^-24 |g| per entry) the retest's allowance covers
    // on both points' distance to the origin.
    checker_.slackGradient(e, report.row, slack_g_.data());
    double norm2 = 0.0;
    for (int i = 0; i < nl; ++i) {
      g[i] = static_cast<float>(slack_g_[i]);
      norm2 += slack_g_[i] * slack_g_[i];
    }
    gerr = 6e-8 * std::sqrt(norm2);
    pool_tol_[s] = v.tol_primal;
  } else {
    return;
  }
  if (sign < 0.0)
    for (int i = 0; i < nl; ++i) g[i] = -g[i];
  // q = g' lawTheta(theta) + c = g' lawTheta(p) + b with theta = p - p* (no yaw wraps at p):
  // b = q - g' lawTheta(p).
  // The element's yaws on the branch theta has at this point: y*_k = y_k - theta_yaw_k.
  const int N = problem_.horizon();
  double* yaw = pool_yaw_.data() + 2 * static_cast<std::size_t>(s);
  yaw[0] = point_[kYaw] - wrapAngle(point_[kYaw] - e.x0[kYaw]);
  yaw[1] = 0.0;
  for (int k = 0; k < N; ++k) {
    const double py = point_[kNx + kRefPerStep * k + 6];
    yaw[1] = std::max(yaw[1], std::fabs(py - wrapAngle(py - e.refs[kRefPerStep * k + 6]) - yaw[0]));
  }
  yaw[1] *= 1.0 + 1e-12;
  // The norm of the gradient in theta (the path's coordinates), >= |g|.
  pool_norm_[s] = lawRowNorm(g, N) * (1.0 + 1e-6);
  pool_b_[s] = report.value - floatDot(g, point_law_.data(), nl);
  pool_gerr_[s] = gerr;
  pool_gerr_at_[s] = gerr * point_norm_;
  pool_armed_[s] = 1;
}

void ControllerTable::advancePath(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                                  const Vector6& d) {
  const int n = static_cast<int>(last_refs_.size()) / kRefPerStep;
  double step = std::numeric_limits<double>::infinity();
  const bool sized = refs.size() >= static_cast<Eigen::Index>(kNx) * n;
  if (has_last_point_ && sized) {
    computeTheta(x0, refs, d, last_x0_, last_refs_, last_d_, step_);
    // No tested quantity changes when x0's position and every reference position move by
    // the same vector (no position rows; the cost sees p - r only; mpc_problem.h): that part
    // of the step, the positions' mean per axis, is left out of its length.
    for (int a = 0; a < 3; ++a) {
      double mean = step_[kPx + a];
      for (int k = 0; k < n; ++k) mean += step_[kNx + kRefPerStep * k + a];
      mean /= n + 1;
      step_[kPx + a] -= mean;
      for (int k = 0; k < n; ++k) step_[kNx + kRefPerStep * k + a] -= mean;
    }
    // Rounded up: the bound must not be shorter than the true distance.
    step = step_.norm() * (1.0 + 1e-12) + 1e-300;
  }
  if (std::isfinite(step)) {
    path_ += step;
  } else {
    std::fill(reject_until_.begin(), reject_until_.end(), -1.0);
    path_ = 0.0;
  }
  has_last_point_ = sized && x0.allFinite() && refs.allFinite() && d.allFinite();
  point_valid_ = has_last_point_;
  if (!has_last_point_) return;
  last_x0_ = x0;
  last_d_ = d;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < kRefPerStep; ++j)
      last_refs_[kRefPerStep * k + j] = refs[kNx * k + kRefIndex[j]];
  point_.head<kNx>() = x0;
  point_.segment(kNx, last_refs_.size()) = last_refs_;
  point_.tail<kNd>() = d;
  lawTheta(point_.data(), n, point_law_.data());
  // Both vectors the retest's products read: b's (double) and q's (float).
  point_norm_ = std::max(point_.norm(), point_law_.norm());
  double norm2 = 0.0;
  for (int i = 0; i < point_law_.size(); ++i) {
    point_f_[i] = static_cast<float>(point_law_[i]);
    norm2 += static_cast<double>(point_f_[i]) * point_f_[i];
  }
  point_f_norm_ = std::sqrt(norm2) * (1.0 + 1e-6);
  yaw_spread_ = 0.0;
  for (int k = 0; k < n; ++k)
    yaw_spread_ = std::max(yaw_spread_, std::fabs(last_refs_[kRefPerStep * k + 6] - x0[kYaw]));
  yaw_spread_ *= 1.0 + 1e-12;
}

QueryResult ControllerTable::query(const Vector12& x0,
                                   const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                   double now_s, double exact_stationarity) {
  QueryResult res;
  advancePath(x0, refs, d);
  const int n = size();
  successor_rejected_count_ = 0;
  // The last tick's server: at the front, or a few places behind it when elements arrived
  // since. Once the scan is past it, it failed, and its successors are tested before the rest.
  int server = -1;
  if (links_ > 0 && server_slot_ >= 0) {
    const auto end = slot_.begin() + std::min(n, kServerSearch);
    const auto it = std::find(slot_.begin(), end, server_slot_);
    if (it != end) server = static_cast<int>(it - slot_.begin());
  }
  server_slot_ = -1;
  // Alg. 1 lines 7-15: the first valid element in LRU order.
  int i = nextCandidate(0, res);
  for (;; i = nextCandidate(i + 1, res)) {
    if (server >= 0 && i > server) {
      left_slot_ = slot_[server];
      left_gen_ = slot_gen_[left_slot_];
      const int j = testSuccessors(server, x0, refs, d, exact_stationarity, res);
      server = -1;
      if (j >= 0) {
        i = j;
        res.successor = true;
        break;
      }
    }
    if (i >= n) break;
    if (successorRejected(i)) continue;
    const Visit v = visit(i, x0, refs, d, res);
    if (v == Visit::kValid) break;
  }
  if (i >= n) {
    search_for_ = 0;
    return res;
  }
  res.found = true;
  res.id = order_[i]->id;
  res.position = i;
  res.u = checker_.control(*order_[i]);
  const bool inexact =
      exact_stationarity > 0.0 && res.last_report.stationarity > exact_stationarity;
  if (!inexact) {
    search_for_ = 0;
    return use(res, now_s);
  }
  // Valid but inexact while the reference holds: look further back for a valid exact one,
  // at most kSearchBudget tests' worth per tick, resuming where the last tick stopped while
  // the same element serves at the front and nothing else changed the order.
  res.exact_search = true;
  const KktReport first_report = res.last_report;
  int from = i + 1;
  if (i == 0 && search_for_ == res.id) from = std::max(from, search_from_);
  int budget = kSearchBudget;
  int j = from;
  while (budget > 0 && (j = nextCandidate(j, res)) < n) {
    if (successorRejected(j)) {
      ++j;
      continue;
    }
    const int checked = res.checked, nonlinear = res.nonlinear_checked;
    const Visit v = visit(j, x0, refs, d, res);
    budget -= (res.checked - checked) + kNonlinearCost * (res.nonlinear_checked - nonlinear);
    if (v == Visit::kValid && res.last_report.stationarity <= exact_stationarity) {
      res.id = order_[j]->id;
      res.position = j;
      res.u = checker_.control(*order_[j]);
      search_for_ = 0;
      return use(res, now_s);
    }
    ++j;
  }
  res.last_report = first_report;
  res.exact_search_done = j >= n;
  // After use() the first valid element is at the front and positions after i are as they
  // were: the search resumes at j.
  search_for_ = res.id;
  search_from_ = j;
  return use(res, now_s);
}

int ControllerTable::testSuccessors(int after, const Vector12& x0,
                                    const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                    double exact_stationarity, QueryResult& res) {
  const std::size_t base = static_cast<std::size_t>(left_slot_) * links_;
  for (int m = 0; m < links_; ++m) {
    const int s = succ_slot_[base + m];
    if (s < 0 || succ_gen_[base + m] != slot_gen_[s]) continue;
    // Positions up to `after` were tested (or passed over) on this query already.
    const auto it = std::find(slot_.begin() + after + 1, slot_.end(), s);
    if (it == slot_.end()) continue;
    const int j = static_cast<int>(it - slot_.begin());
    if (path_ < reject_until_[j]) continue;  // its rejection bound still passes over it
    ++res.successor_tests;
    if (visit(j, x0, refs, d, res) == Visit::kValid) {
      if (exact_stationarity > 0.0 && res.last_report.stationarity > exact_stationarity) return -1;
      return j;
    }
    successor_rejected_[successor_rejected_count_++] = j;
  }
  return -1;
}

int ControllerTable::nextCandidate(int from, QueryResult& res) const {
  // Most elements of a large table are passed over by their bound: a tight loop over the
  // bounds alone, not a visit() each.
  const int n = size();
  int i = from;
  while (i < n && path_ < reject_until_[i]) ++i;
  res.skipped += i - from;
  // A successor rejected on this query is counted once, where it was tested.
  for (int h = 0; h < successor_rejected_count_; ++h)
    res.skipped -= successor_rejected_[h] >= from && successor_rejected_[h] < i;
  return i;
}

ControllerTable::Visit ControllerTable::visit(int i, const Vector12& x0,
                                              const Eigen::Ref<const Eigen::VectorXd>& refs,
                                              const Vector6& d, QueryResult& res) {
  // i comes from nextCandidate(): its rejection bound does not pass over it.
  const int s = slot_[i];
  double q, allowance;
  if (retest(s, q, allowance)) {
    const double deficit = -pool_tol_[s] - q - allowance;
    if (deficit > 0.0) {  // still fails: a reject the full test makes too
      ++res.retested;
      reject_until_[i] = path_ + deficit / (pool_norm_[s] + 1e-300) * (1.0 - 1e-6);
      return Visit::kRejected;
    }
  }
  TableElement& e = *order_[i];
  ++res.checked;
  checker_.theta(e, x0, refs, d);
  if (!checker_.linearTest(e, res.last_report)) {
    reject_until_[i] = path_ + res.last_report.reject_reach;
    arm(s, e, res.last_report);
    return Visit::kRejected;
  }
  pool_armed_[s] = 0;
  ++res.nonlinear_checked;
  if (checker_.nonlinearTest(e, x0, refs, d, res.last_report)) return Visit::kValid;
  const KktReport& r = res.last_report;
  const ValiditySettings& v = problem_.settings().validity;
  if (v.near_eps > v.eps && r.result == CheckResult::kStationarity &&
      r.stationarity <= v.near_eps && r.complementarity <= v.delta && r.max_g <= v.tol_g &&
      (!res.near || r.stationarity < res.near_stationarity)) {
    res.near = true;
    res.near_id = e.id;
    res.near_stationarity = r.stationarity;
    res.near_u = checker_.control(e);
    near_U_ = checker_.lastInputs();  // same size: no allocation
  }
  return Visit::kRejected;
}

QueryResult ControllerTable::use(QueryResult& res, double now_s) {
  const int i = res.position;
  order_[i]->last_used_s = now_s;
  const int s = slot_[i];
  server_slot_ = s;
  // The hand-over from the last server that failed: s becomes its most recent successor.
  if (left_slot_ >= 0 && left_slot_ != s && slot_gen_[left_slot_] == left_gen_ && links_ > 0) {
    int* succ = succ_slot_.data() + static_cast<std::size_t>(left_slot_) * links_;
    std::uint32_t* gen = succ_gen_.data() + static_cast<std::size_t>(left_slot_) * links_;
    int m = 0;
    while (m < links_ - 1 && !(succ[m] == s && gen[m] == slot_gen_[s])) ++m;
    for (; m > 0; --m) succ[m] = succ[m - 1], gen[m] = gen[m - 1];
    succ[0] = s;
    gen[0] = slot_gen_[s];
  }
  left_slot_ = -1;
  // Move to the front, keeping the others' order (pointer moves only).
  std::rotate(order_.begin(), order_.begin() + i, order_.begin() + i + 1);
  std::rotate(reject_until_.begin(), reject_until_.begin() + i, reject_until_.begin() + i + 1);
  std::rotate(slot_.begin(), slot_.begin() + i, slot_.begin() + i + 1);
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
    reject_until_.pop_back();
    freeSlot(slot_.back());
    slot_.pop_back();
    ++evictions_;
  }
  if (element->id == 0) element->id = next_id_;
  next_id_ = std::max(next_id_, element->id + 1);
  element->last_used_s = now_s;
  order_.insert(order_.begin(), std::move(element));
  reject_until_.insert(reject_until_.begin(), -1.0);
  const int s = free_slots_.back();
  free_slots_.pop_back();
  pool_armed_[s] = 0;
  std::fill_n(succ_slot_.begin() + static_cast<std::ptrdiff_t>(s) * links_, links_, -1);
  slot_.insert(slot_.begin(), s);
  search_for_ = 0;
  return evicted;
}

void ControllerTable::moveToBack(int position) {
  if (position < 0 || position >= size()) return;
  std::rotate(order_.begin() + position, order_.begin() + position + 1, order_.end());
  std::rotate(reject_until_.begin() + position, reject_until_.begin() + position + 1,
              reject_until_.end());
  std::rotate(slot_.begin() + position, slot_.begin() + position + 1, slot_.end());
  search_for_ = 0;
}

std::vector<ControllerTable::ElementPtr> ControllerTable::clear() {
  std::vector<ElementPtr> out;
  out.reserve(order_.size());
  clear([&out](ElementPtr e) { out.push_back(std::move(e)); });
  return out;
}

}  // namespace npe

#include "npe_control/core/validity.h"

#include "npe_control/core/finite.h"
#include "npe_control/core/float_dot.h"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

namespace npe {
namespace {

// Whether a quantity clears its tolerance by bound (ValidityChecker::linearTest): its margin
// at the anchor plus the tolerance covers its gradient norm times the reach plus its
// deviation bound times rho; margin and norm in bfloat16.
bool clearsByBound(std::uint16_t margin, std::uint16_t norm, float dev, double tol, double reach,
                   double rho) {
  return fromBf16(margin) + tol >= fromBf16(norm) * reach + static_cast<double>(dev) * rho;
}

// clearsByBound on quantities [0, n) into clear[i] (the same double arithmetic per
// quantity). Returns how many do not clear. Four at a time: the bfloat16 pairs widen with
// one unpack, and the sums run two per instruction.
int screenQuantities(const std::uint16_t* margin, const std::uint16_t* norm, const float* dev,
                     int n, double tol, double reach, double rho, char* clear) {
  int i = 0, failing = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  const __m128d vtol = _mm_set1_pd(tol), vreach = _mm_set1_pd(reach), vrho = _mm_set1_pd(rho);
  for (; i + 4 <= n; i += 4) {
    const __m128 m = _mm_castsi128_ps(
        _mm_unpacklo_epi16(zero, _mm_loadl_epi64(reinterpret_cast<const __m128i*>(margin + i))));
    const __m128 g = _mm_castsi128_ps(
        _mm_unpacklo_epi16(zero, _mm_loadl_epi64(reinterpret_cast<const __m128i*>(norm + i))));
    const __m128 d = _mm_loadu_ps(dev + i);
    const __m128d lhs0 = _mm_add_pd(_mm_cvtps_pd(m), vtol);
    const __m128d lhs1 = _mm_add_pd(_mm_cvtps_pd(_mm_movehl_ps(m, m)), vtol);
    const __m128d rhs0 =
        _mm_add_pd(_mm_mul_pd(_mm_cvtps_pd(g), vreach), _mm_mul_pd(_mm_cvtps_pd(d), vrho));
    const __m128d rhs1 = _mm_add_pd(_mm_mul_pd(_mm_cvtps_pd(_mm_movehl_ps(g, g)), vreach),
                                    _mm_mul_pd(_mm_cvtps_pd(_mm_movehl_ps(d, d)), vrho));
    const int bits = _mm_movemask_pd(_mm_cmpge_pd(lhs0, rhs0)) |
                     (_mm_movemask_pd(_mm_cmpge_pd(lhs1, rhs1)) << 2);
    for (int b = 0; b < 4; ++b) {
      const bool c = (bits >> b) & 1;
      clear[i + b] = c;
      failing += !c;
    }
  }
#endif
  for (; i < n; ++i) {
    const bool c = clearsByBound(margin[i], norm[i], dev[i], tol, reach, rho);
    clear[i] = c;
    failing += !c;
  }
  return failing;
}

// float(x) with subnormal results flushed to 0 (a subnormal operand makes the float-to-double
// conversions of later checks orders of magnitude slower). The anchor's margins cover the
// 1e-38 this loses.
float anchorFloat(double x) {
  const float f = static_cast<float>(x);
  return std::fabs(f) < std::numeric_limits<float>::min() ? 0.0f : f;
}

// The float next below f (not NaN), as std::nextafter(f, -inf) gives it, without the call.
float floatBelow(float f) {
  if (f == 0.0f) return -std::numeric_limits<float>::denorm_min();
  std::uint32_t bits;
  std::memcpy(&bits, &f, sizeof(bits));
  bits = f > 0.0f ? bits - 1u : bits + 1u;  // sign and magnitude: down for +, up for -
  std::memcpy(&f, &bits, sizeof(f));
  return f;
}

// A float <= m - allowance (1 + |m|): an anchor margin (TableElement::Screening), rounded
// down and never subnormal. Non-decreasing in m: the margin of the smaller of two slacks is
// the smaller margin.
float anchorMargin(double m, double allowance) {
  const double x = m - allowance * (1.0 + std::fabs(m));
  float f = static_cast<float>(x);
  if (static_cast<double>(f) > x) f = floatBelow(f);
  if (std::fabs(f) < std::numeric_limits<float>::min())
    f = f > 0.0f ? 0.0f : -std::numeric_limits<float>::min();
  return f;
}

}  // namespace

double translationFreeDistanceSquared(const float* a, const double* theta, int horizon) {
  // |P d|^2 = |d|^2 - (N + 1) |mean|^2 (P d is d less its projection on the translations),
  // with the float-to-double distance for |d|^2. The difference cancels where the
  // translation is most of d: the rounding of both terms (below 2e-14 |d|^2 for theta's
  // entries at N <= 30) is added back 5 times over, so the result never falls short.
  double mean2 = 0.0;
  for (int ax = 0; ax < 3; ++ax) {
    double sum = theta[kPx + ax] - static_cast<double>(a[kPx + ax]);
    for (int k = 0; k < horizon; ++k) {
      const int i = kNx + kRefPerStep * k + ax;
      sum += theta[i] - static_cast<double>(a[i]);
    }
    mean2 += sum * sum;
  }
  const double d2 = floatDistanceSquared(a, theta, thetaSize(horizon));
  return std::max(d2 - mean2 / (horizon + 1), 0.0) + 1e-13 * d2;
}

const char* toString(CheckResult r) {
  switch (r) {
    case CheckResult::kValid:
      return "valid";
    case CheckResult::kNegativeMultiplier:
      return "negative_multiplier";
    case CheckResult::kNegativeSlack:
      return "negative_slack";
    case CheckResult::kStationarity:
      return "stationarity";
    case CheckResult::kComplementarity:
      return "complementarity";
    case CheckResult::kInfeasibleRollout:
      return "infeasible_rollout";
    case CheckResult::kNonFinite:
      return "non_finite";
    case CheckResult::kMismatch:
      return "mismatch";
  }
  return "unknown";
}

ValidityChecker::ValidityChecker(const MpcProblem& p)
    : problem_(p),
      layout_(p),
      force_gain_(forceGain(p.model())),
      decay_(layout_.velocity_decay_float),
      xs_(p.horizon() + 1),
      stages_(4 * p.model().substeps() * p.horizon()) {
  const int n = p.numInputs(), m = p.numStateRows() + 2 * n;
  theta_.setZero(thetaSize(p.horizon()));
  theta_law_.setZero(lawThetaSize(p.horizon()));
  lam_.setZero(m);
  ubar_.setZero(n);
  U_.setZero(n);
  grad_.setZero(n);
  lam_rows_.setZero(m);
  lam_nonzero_.assign(m, 0);
  diag_.setZero(n);
  kv_.setZero(n);
  z_.setZero(layout_.entries() * p.horizon());
  pinned_.assign(n, 0);
  slack_pinned_.assign(n, 0);
  slack_cu_.setZero(n);
  input_screened_.assign(n, 0);
  state_screened_.assign(layout_.entries() * p.horizon(), 0);
  slack_u_.setZero(n);
  slack_x_.setZero(layout_.entries() * p.horizon());
  row_active_.assign(m, 0);
  row_elastic_.assign(p.numStateRows(), 0);
  g_.setZero(p.numStateRows());
  refs_cached_.setZero(kNx * p.horizon());
  x_target_.setZero(kNx * p.horizon());
  u_target_.setZero(p.numInputs());
}

void ValidityChecker::updateTargets(const Eigen::Ref<const Eigen::VectorXd>& refs,
                                    const Vector6& d) {
  // The targets depend on (refs, d) only, which one query shares among all the elements it
  // checks: recomputed only when they change (a compare is far cheaper than the trig).
  const int nr = static_cast<int>(refs_cached_.size());
  if (targets_valid_ && d == d_cached_ &&
      std::memcmp(refs.data(), refs_cached_.data(), sizeof(double) * nr) == 0)
    return;
  refs_cached_ = refs.head(nr);
  d_cached_ = d;
  problem_.horizonTargets(refs, d, x_target_, u_target_);
  targets_valid_ = true;
}

void ValidityChecker::theta(const TableElement& e, const Vector12& x0,
                            const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d) {
  computeTheta(x0, refs, d, e.x0, e.refs, e.d, theta_);
  lawTheta(theta_.data(), problem_.horizon(), theta_law_.data());
  ubar_valid_ = false;
  grad_of_ = nullptr;
}

void ValidityChecker::computeUbar(const TableElement& e) {
  // Free inputs from K's rows (in input order), pinned ones k_j.
  const int n = static_cast<int>(e.k.size()), nl = static_cast<int>(theta_law_.size());
  floatRowsDot(e.K.data(), static_cast<int>(e.K.rows()), nl, theta_law_.data(), nl, kv_.data());
  for (int j = 0, row = 0; j < n; ++j) ubar_[j] = (pinned_[j] ? 0.0 : kv_[row++]) + e.k[j];
  ubar_valid_ = true;
}

const Eigen::VectorXd& ValidityChecker::inputDeviation(const TableElement& e) {
  if (!ubar_valid_) {
    pinnedInputs(e, problem_.numStateRows(), pinned_);
    computeUbar(e);
  }
  return ubar_;
}

bool ValidityChecker::linearTest(const TableElement& e, KktReport& report) {
  const ValiditySettings& v = problem_.settings().validity;
  report = KktReport();
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int na = static_cast<int>(e.active.size());
  if (e.thetaSize() != theta_.size() || e.L.cols() != e.K.cols() || e.horizon() != N ||
      !e.screeningPrepared() || e.x_nom.size() != z_.size() || e.k.size() != n ||
      e.refs.size() != kRefPerStep * N || e.lin.size() != kLinFloatsPerStep * N ||
      e.dev_l.size() != na || e.dev_u.size() != n || e.dev_x.size() != z_.size() ||
      e.l.size() != na || e.diag_h.size() != n) {
    report.result = CheckResult::kMismatch;
    return false;
  }
  // |theta|^2 is finite iff every entry is (and none is beyond 1e154, refused as well).
  const double tn2 = theta_.squaredNorm();
  if (!std::isfinite(tn2)) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  const int per = problem_.rowsPerStep(), ne = layout_.entries(), nt = e.thetaSize();
  const int nl = static_cast<int>(theta_law_.size());
  const double* tl = theta_law_.data();
  const int nd0 = thetaDisturbanceOffset(N);
  const Eigen::VectorXd& u_min = problem_.UMin();
  const Eigen::VectorXd& u_max = problem_.UMax();

  // Each quantity (multiplier, input, state entry) of the float law is within dev |(theta,
  // 1)| of the double law's (TableElement::dev_*): it passes only with that much to spare,
  // plus an allowance for the rounding of both evaluations (norm: its gradient's norm).
  constexpr double kRounding = 1e-10;
  const double tn = std::sqrt(tn2), rho = std::sqrt(tn2 + 1.0);
  auto guard = [&](double magnitude, double norm, float dev) {
    return static_cast<double>(dev) * rho + kRounding * (1.0 + magnitude + norm * tn);
  };
  // Bound screening (TableElement::Screening): the margin m at the anchor (less its own
  // rounding allowance) bounds the quantity's margin here from below by m - g reach, g its
  // gradient norm, reach >= |P (theta - theta at anchoring)| (P: less the translation of x0's
  // and the reference positions, translationFreeDistanceSquared); a quantity passes unevaluated if
  // m - tol >= g reach' + dev rho, reach' = reach (1 + 2e-10) + 2e-10 |theta| covering the
  // rounding allowance of the larger |theta|. Every decision is the full evaluation's.
  TableElement::Screening& sc = e.screen;
  const bool screened = sc.anchored;
  double reach = 0.0;
  if (screened) {
    reach = std::sqrt(translationFreeDistanceSquared(sc.theta.data(), theta_.data(), N)) *
                (1.0 + 1e-12) +
            sc.theta_offset + 1e-12 * (1.0 + tn + sc.theta_norm);
    reach = reach * (1.0 + 2.0 * kRounding) + 2.0 * kRounding * tn;
  }
  // Input j's slacks to its upper and lower bound.
  auto inputFails = [&](double s_up, double s_lo, int j) {
    return s_up - guard(std::fabs(s_up), fromBf16(sc.unorm[j]), e.dev_u[j]) < -v.tol_primal ||
           s_lo - guard(std::fabs(s_lo), fromBf16(sc.unorm[j]), e.dev_u[j]) < -v.tol_primal;
  };
  // A quantity q that fails (q < -tol) fails at every theta' with |theta' - theta| <= reach
  // = (-tol - q) / g (q affine in theta, g >= its gradient's norm): the deficit less a
  // rounding allowance, shrunk by 1e-6, so that no rounding makes a bound longer.
  auto rejectReach = [&](double q, double norm, double tol) {
    const double deficit = -tol - q - 1e-9 * (1.0 + std::fabs(q) + norm * tn);
    if (!(deficit > 0.0)) return 0.0;
    if (!(norm > 0.0)) return std::numeric_limits<double>::infinity();
    return deficit / (norm * (1.0 + 1e-6) + 1e-300) * (1.0 - 1e-6);
  };
  rows_evaluated_ = 0;

  // Multipliers first: few rows, and a negative one rejects most elements early. After the
  // first negative one the others are evaluated too (a dot product each): the report names
  // the one that stays negative over the longest reach (ControllerTable's bounds).
  for (int i = 0; i < na; ++i) {
    if (screened && clearsByBound(sc.lam[i], sc.lnorm[i], e.dev_l[i], v.tol_dual, reach, rho))
      continue;
    ++rows_evaluated_;
    lam_[i] = floatDot(e.L.row(i).data(), tl, nl) + e.l[i];
    if (lam_[i] - guard(std::fabs(lam_[i]), fromBf16(sc.lnorm[i]), e.dev_l[i]) < -v.tol_dual) {
      const double reach = rejectReach(lam_[i], fromBf16(sc.lnorm[i]), v.tol_dual);
      if (report.result != CheckResult::kNegativeMultiplier || reach > report.reject_reach) {
        report.result = CheckResult::kNegativeMultiplier;
        report.row = e.active[i];
        report.value = lam_[i];
        report.reject_reach = reach;
      }
    }
  }
  if (report.result == CheckResult::kNegativeMultiplier) return false;

  pinnedInputs(e, ns, pinned_);
  if (static_cast<int>(std::count(pinned_.begin(), pinned_.end(), 0)) != e.K.rows()) {
    report.result = CheckResult::kMismatch;
    return false;
  }
  // The elastic rows are no rows of the law (TableElement::elastic): untested here, like the
  // active ones, whose multipliers were tested above.
  for (int r : e.active) row_active_[r] = 1;
  for (int r : e.elastic) row_active_[r] = 1;
  struct ClearRows {  // row_active_ back to all zero on every return
    std::vector<char>& rows;
    const std::vector<int>& active;
    const std::vector<int>& elastic;
    ~ClearRows() {
      for (int r : active) rows[r] = 0;
      for (int r : elastic) rows[r] = 0;
    }
  } clear_rows{row_active_, e.active, e.elastic};

  // The state entries by their bounds: if all pass, the inputs by theirs, and a few inputs
  // that do not are evaluated row by row; Ubar is not formed as a whole. Else (or with more
  // inputs to evaluate) everything is evaluated below, four rows of K at a time, and the
  // element gets a new anchor.
  if (screened) {
    const bool states_clear =
        screenQuantities(sc.x.data(), sc.xnorm.data(), e.dev_x.data(), ne * N, v.tol_primal, reach,
                         rho, state_screened_.data()) == 0;
    constexpr int kSingleRows = 4;
    const int unscreened =
        states_clear ? screenQuantities(sc.ubar.data(), sc.unorm.data(), e.dev_u.data(), n,
                                        v.tol_primal, reach, rho, input_screened_.data())
                     : 0;
    if (states_clear && unscreened <= kSingleRows) {
      for (int j = 0, row = 0; j < n; ++j) {
        row += !pinned_[j];
        if (input_screened_[j]) continue;
        const double ubar = (pinned_[j] ? 0.0 : floatDot(e.K.row(row - 1).data(), tl, nl)) + e.k[j];
        const double u = e.U[j] + ubar;
        const double s_up = u_max[j] - u, s_lo = u - u_min[j];
        if (inputFails(s_up, s_lo, j)) {
          report.result = CheckResult::kNegativeSlack;
          report.row = s_up < s_lo ? ns + j : ns + n + j;
          report.value = std::min(s_up, s_lo);
          report.reject_reach = rejectReach(report.value, fromBf16(sc.unorm[j]), v.tol_primal);
          return false;
        }
      }
      return true;
    }
  }

  // Step by step: Ubar of step k (its rows of K), the inputs of step k, then the recursion
  // to step k + 1 and its inactive state rows, so that a rejection at step k evaluates no
  // later step. The margins go to the anchor (lowest margin of each quantity).
  for (int q = 0; q < ne * N; ++q) slack_x_[q] = std::numeric_limits<double>::infinity();
  double z[kLinStates];
  for (int i = 0; i < kLinStates; ++i) z[i] = theta_[kLinFirst + i];
  const double* fd = theta_.data() + nd0;  // f_d (3), tau_d (3)
  int row = 0;                             // next row of K
  for (int k = 0; k < N; ++k) {
    int free_k = 0;
    for (int j = kNu * k; j < kNu * (k + 1); ++j) free_k += !pinned_[j];
    floatRowsDot(e.K.data() + static_cast<long>(row) * nl, free_k, nl, tl, nl, kv_.data() + row);
    for (int j = kNu * k; j < kNu * (k + 1); ++j) {
      ubar_[j] = (pinned_[j] ? 0.0 : kv_[row++]) + e.k[j];
      const double u = e.U[j] + ubar_[j];
      const double s_up = u_max[j] - u, s_lo = u - u_min[j];
      if (inputFails(s_up, s_lo, j)) {
        report.result = CheckResult::kNegativeSlack;
        report.row = s_up < s_lo ? ns + j : ns + n + j;
        report.value = std::min(s_up, s_lo);
        report.reject_reach = rejectReach(report.value, fromBf16(sc.unorm[j]), v.tol_primal);
        return false;
      }
      slack_u_[j] = std::min(s_up, s_lo);
    }
    // The state rows' recursion (TableElement::lin) on the entries kLinFirst.., in double.
    const float* a = e.lin.data() + kLinFloatsPerStep * k;
    const double u[kNu] = {ubar_[kNu * k], ubar_[kNu * k + 1] + fd[3], ubar_[kNu * k + 2] + fd[4],
                           ubar_[kNu * k + 3] + fd[5]};
    double zn[kLinStates];
    for (int i = 0; i < 3; ++i, a += 10) {
      const double s1 = decay_[i] * z[i] + static_cast<double>(a[0]) * z[3] +
                        static_cast<double>(a[1]) * z[4] + static_cast<double>(a[2]) * z[5];
      const double s2 = static_cast<double>(a[3]) * z[6] + static_cast<double>(a[4]) * z[7] +
                        static_cast<double>(a[5]) * z[8];
      const double s3 = static_cast<double>(a[6]) * u[0] + static_cast<double>(a[7]) * u[1] +
                        static_cast<double>(a[8]) * u[2] + static_cast<double>(a[9]) * u[3];
      zn[i] = (s1 + s2) + (s3 + force_gain_[i] * fd[i]);
    }
    for (int i = 0; i < 3; ++i, a += 8) {
      // d[roll pitch yaw]+/d yaw = (0, 0, 1) (TableElement::lin).
      double s1 = static_cast<double>(a[0]) * z[3] + static_cast<double>(a[1]) * z[4];
      if (i == 2) s1 += z[5];
      const double s2 = static_cast<double>(a[2]) * z[6] + static_cast<double>(a[3]) * z[7] +
                        static_cast<double>(a[4]) * z[8];
      const double s3 = static_cast<double>(a[5]) * u[1] + static_cast<double>(a[6]) * u[2] +
                        static_cast<double>(a[7]) * u[3];
      zn[3 + i] = (s1 + s2) + s3;
    }
    for (int i = 0; i < 3; ++i, a += 6) {
      const double s1 = static_cast<double>(a[0]) * z[6] + static_cast<double>(a[1]) * z[7] +
                        static_cast<double>(a[2]) * z[8];
      const double s2 = static_cast<double>(a[3]) * u[1] + static_cast<double>(a[4]) * u[2] +
                        static_cast<double>(a[5]) * u[3];
      zn[6 + i] = s1 + s2;
    }
    std::copy(zn, zn + kLinStates, z);
    for (int q = 0; q < ne; ++q) z_[ne * k + q] = z[layout_.entry_state[q] - kLinFirst];
    for (int i = 0; i < per; ++i) {
      if (row_active_[k * per + i]) continue;
      ++rows_evaluated_;
      const StateRow& sr = problem_.stateRows()[i];
      const int q = ne * k + layout_.row_entry[i];
      const double s = sr.bound - sr.sign * (static_cast<double>(e.x_nom[q]) + z_[q]);
      if (s - guard(std::fabs(s), fromBf16(sc.xnorm[q]), e.dev_x[q]) < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = k * per + i;
        report.value = s;
        report.reject_reach = rejectReach(s, fromBf16(sc.xnorm[q]), v.tol_primal);
        return false;
      }
      slack_x_[q] = std::min(slack_x_[q], s);
    }
  }
  ubar_valid_ = true;
  // A passing element is likely checked again next tick near here: anchor it at this theta
  // (rounded to float; the offset covers the rounding).
  for (int i = 0; i < nt; ++i) sc.theta[i] = anchorFloat(theta_[i]);
  sc.theta_offset =
      std::sqrt(floatDistanceSquared(sc.theta.data(), theta_.data(), nt)) * (1.0 + 1e-12) + 1e-300;
  sc.theta_norm = sc.theta.cast<double>().norm();
  for (int j = 0; j < n; ++j) sc.ubar[j] = bf16Down(anchorMargin(slack_u_[j], kRounding));
  // An entry whose rows are all active has no margin to keep (the largest float).
  for (int q = 0; q < ne * N; ++q)
    sc.x[q] = bf16Down(slack_x_[q] == std::numeric_limits<double>::infinity()
                           ? std::numeric_limits<float>::max()
                           : anchorMargin(slack_x_[q], kRounding));
  for (int i = 0; i < na; ++i)
    sc.lam[i] = bf16Down(anchorMargin(floatDot(e.L.row(i).data(), tl, nl) + e.l[i], kRounding));
  sc.anchored = true;
  return true;
}

void ValidityChecker::slackGradient(const TableElement& e, int row, double* g) {
  const int N = problem_.horizon(), per = problem_.rowsPerStep(), n = problem_.numInputs();
  const int nl = static_cast<int>(theta_law_.size()), nd0 = thetaDisturbanceOffset(N);
  std::fill(g, g + nl, 0.0);
  const int step = row / per, i_row = row % per;
  const StateRow& sr = problem_.stateRows()[i_row];
  // lam = d slack / d z[step + 1], then d slack / d z[j] going back; d slack / d Ubar[j] into
  // slack_cu_, d slack / d (f_d, tau_d) into cd. The transpose of linearTest's recursion.
  double lam[kLinStates] = {};
  lam[layout_.entry_state[layout_.row_entry[i_row]] - kLinFirst] = -sr.sign;
  double cd[kNd] = {};
  for (int j = step; j >= 0; --j) {
    const float* av = e.lin.data() + kLinFloatsPerStep * j;  // v rows, 10 each
    const float* ae = av + 30;                               // euler rows, 8 each
    const float* aw = av + 54;                               // w rows, 6 each
    double cu[kNu] = {};
    double ln[kLinStates] = {};
    for (int i = 0; i < 3; ++i) {
      const float* a = av + 10 * i;
      const double l = lam[i];
      for (int m = 0; m < kNu; ++m) cu[m] += l * static_cast<double>(a[6 + m]);
      for (int c = 0; c < 6; ++c) ln[3 + c] += l * static_cast<double>(a[c]);
      ln[i] += decay_[i] * l;
      cd[i] += force_gain_[i] * l;
    }
    for (int i = 0; i < 3; ++i) {
      const float* a = ae + 8 * i;
      const double l = lam[3 + i];
      ln[3] += l * static_cast<double>(a[0]);
      ln[4] += l * static_cast<double>(a[1]);
      for (int c = 0; c < 3; ++c) ln[6 + c] += l * static_cast<double>(a[2 + c]);
      for (int m = 0; m < 3; ++m) cu[1 + m] += l * static_cast<double>(a[5 + m]);
    }
    ln[5] += lam[5];  // d yaw+ / d yaw = 1
    for (int i = 0; i < 3; ++i) {
      const float* a = aw + 6 * i;
      const double l = lam[6 + i];
      for (int c = 0; c < 3; ++c) ln[6 + c] += l * static_cast<double>(a[c]);
      for (int m = 0; m < 3; ++m) cu[1 + m] += l * static_cast<double>(a[3 + m]);
    }
    for (int m = 0; m < 3; ++m) cd[3 + m] += cu[1 + m];  // tau_d adds to the torques
    for (int m = 0; m < kNu; ++m) slack_cu_[kNu * j + m] = cu[m];
    std::copy(ln, ln + kLinStates, lam);
  }
  for (int i = 0; i < kLinStates; ++i) g[kLinFirst - kLawThetaOffset + i] += lam[i];
  for (int i = 0; i < kNd; ++i) g[nd0 - kLawThetaOffset + i] += cd[i];
  pinnedInputs(e, problem_.numStateRows(), slack_pinned_);
  for (int j = 0, r = 0; j < kNu * (step + 1) && j < n; ++j) {
    if (slack_pinned_[j]) continue;  // Ubar_j = k_j: no theta in it
    const float* kr = e.K.data() + static_cast<long>(r++) * nl;
    const double c = slack_cu_[j];
    if (c == 0.0) continue;
    for (int col = 0; col < nl; ++col) g[col] += c * static_cast<double>(kr[col]);
  }
}

bool ValidityChecker::nonlinearTest(const TableElement& e, const Vector12& x0,
                                    const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                    KktReport& report) {
  // U = U* + Ubar(theta) (Ubar from the linear test when it ran on this theta).
  if (!ubar_valid_) {
    pinnedInputs(e, problem_.numStateRows(), pinned_);
    computeUbar(e);
  }
  U_ = e.U + ubar_;
  // Multipliers of all rows: L theta + l on the active rows, 0 elsewhere.
  lam_rows_.setZero();
  const int na = static_cast<int>(e.active.size()), nl = static_cast<int>(theta_law_.size());
  for (int i = 0; i < na; ++i)
    lam_rows_[e.active[i]] = floatDot(e.L.row(i).data(), theta_law_.data(), nl) + e.l[i];
  std::copy(e.active.begin(), e.active.end(), lam_nonzero_.begin());
  std::sort(lam_nonzero_.begin(), lam_nonzero_.begin() + na);  // no allocation
  lam_count_ = na;
  addElasticRows(&e.elastic);
  diag_ = e.diag_h.cast<double>();
  const ValiditySettings& v = problem_.settings().validity;
  const double give_up = std::max(v.eps, v.near_eps);
  const bool valid = kktTest(x0, refs, d, report, give_up);
  // The gradient (control()'s Newton step) is complete unless the rollout was not finite or
  // the backward pass stopped early; ubar_ is e's on this theta either way.
  grad_of_ =
      report.result != CheckResult::kNonFinite && report.stationarity <= give_up ? &e : nullptr;
  return valid;
}

bool ValidityChecker::nonlinearTestAt(const Eigen::VectorXd& U, const Eigen::VectorXd& lam_rows,
                                      const Eigen::VectorXd& diag_h, const Vector12& x0,
                                      const Eigen::Ref<const Eigen::VectorXd>& refs,
                                      const Vector6& d, KktReport& report,
                                      const std::vector<int>* elastic) {
  U_ = U;
  lam_rows_ = lam_rows;
  if (elastic)
    for (int r : *elastic) lam_rows_[r] = 0.0;  // not a law's: the rollout's (kktTest)
  lam_count_ = 0;
  for (int r = 0; r < lam_rows_.size(); ++r)
    if (lam_rows_[r] != 0.0) lam_nonzero_[lam_count_++] = r;
  addElasticRows(elastic);
  diag_ = diag_h;
  grad_of_ = nullptr;
  return kktTest(x0, refs, d, report, std::numeric_limits<double>::infinity());
}

void ValidityChecker::addElasticRows(const std::vector<int>* elastic) {
  elastic_ = elastic && !elastic->empty() ? elastic : nullptr;
  if (!elastic_) return;
  // Both lists ascending: merge from the back in place (lam_nonzero_ holds every row's room).
  int a = lam_count_ - 1, b = static_cast<int>(elastic_->size()) - 1;
  lam_count_ += static_cast<int>(elastic_->size());
  for (int w = lam_count_ - 1; b >= 0; --w)
    lam_nonzero_[w] =
        a >= 0 && lam_nonzero_[a] > (*elastic_)[b] ? lam_nonzero_[a--] : (*elastic_)[b--];
}

bool ValidityChecker::kktTest(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                              const Vector6& d, KktReport& report, double give_up) {
  report = KktReport();
  const ValiditySettings& v = problem_.settings().validity;
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int per = problem_.rowsPerStep();
  // The RK4 stages only (adjoint products below): far cheaper than forming A[k], B[k].
  const QuadrotorModel& model = problem_.model();
  const int stages = 4 * model.substeps();
  xs_[0] = x0;
  for (int k = 0; k < N; ++k)
    model.stepStages(xs_[k], U_.segment<kNu>(kNu * k), xs_[k + 1], &stages_[stages * k], d,
                     k > 0 ? &stages_[stages * k - 4] : nullptr);
  problem_.stateConstraints(xs_, g_);
  if (!xs_[N].allFinite()) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  // The elastic rows' multipliers are the penalty's slope at the rollout's violation c = g,
  // rho + eps c (c >= 0; a satisfied row keeps rho, and its complementarity error below is
  // rho |g|: such a row is a constraint, inactive or active, not a penalty). They are not in
  // max g: the law lets them be violated.
  if (elastic_) {
    const NlpSettings& s = problem_.settings().nlp;
    for (int r : *elastic_) {
      lam_rows_[r] = s.elastic_linear + s.elastic_quadratic * std::max(g_[r], 0.0);
      row_elastic_[r] = 1;
    }
    report.max_g = -std::numeric_limits<double>::infinity();
    for (int r = 0; r < ns; ++r)
      if (!row_elastic_[r]) report.max_g = std::max(report.max_g, g_[r]);
    for (int r : *elastic_) row_elastic_[r] = 0;
  } else {
    report.max_g = g_.maxCoeff();
  }
  for (int i = 0; i < n; ++i)
    report.max_g = std::max({report.max_g, U_[i] - problem_.UMax()[i], problem_.UMin()[i] - U_[i]});
  // Complementarity on every row: |lam_r g_r|, zero on the rows without a multiplier.
  double comp = 0.0;
  int comp_row = -1;
  for (int q = 0; q < lam_count_; ++q) {
    const int r = lam_nonzero_[q];
    const double g = r < ns       ? g_[r]
                     : r < ns + n ? U_[r - ns] - problem_.UMax()[r - ns]
                                  : problem_.UMin()[r - ns - n] - U_[r - ns - n];
    // An elastic row's violation is its slack's (complementary to rho + eps c - lam = 0).
    const double c = elastic_ && r < ns && std::binary_search(elastic_->begin(), elastic_->end(), r)
                         ? lam_rows_[r] * std::max(-g, 0.0)
                         : std::fabs(lam_rows_[r] * g);
    if (c > comp) comp = c, comp_row = r;
  }
  report.complementarity = comp;

  // One backward pass for the Lagrangian gradient (doc/formulation.md "Validity"):
  //   p[N] = W_N e[N] + Gx[N]' lam_x[N],  dL/du[k] = B[k]' p[k+1] + R (u[k]-u_h) + lam_u,
  //   p[k] = A[k]' p[k+1] + Q e[k] + Gx[k]' lam_x[k],
  // with A[k]' p and B[k]' p as adjoint products through step k's RK4 stages.
  updateTargets(refs, d);
  const double yaw_n = MpcProblem::terminalYaw(refs);
  const double cos_n = std::cos(yaw_n), sin_n = std::sin(yaw_n);
  Vector12 ap = Vector12::Zero();  // A[k+1]' p[k+2] from the previous iteration
  Vector12 p;
  Vector4 bp;
  double worst = 0.0;
  int worst_i = -1;
  // A ratio above give_up decides nothing more (KktReport::stationarity): the pass stops at
  // the first step whose inputs exceed it.
  int q = lam_count_ - 1;  // the last state row with a multiplier, walked down with k
  while (q >= 0 && lam_nonzero_[q] >= ns) --q;
  for (int k = N - 1; k >= 0; --k) {
    const Vector12 e_k = MpcProblem::stateError(xs_[k + 1], x_target_.segment<kNx>(kNx * k));
    // Q is diagonal; only the last step's W_N is dense.
    if (k + 1 < N)
      p = problem_.qDiag().cwiseProduct(e_k);
    else
      p = problem_.terminalWeightTimes(e_k, cos_n, sin_n);
    p += ap;
    for (; q >= 0 && lam_nonzero_[q] >= k * per; --q) {
      const int r = lam_nonzero_[q];
      const StateRow& row = problem_.stateRows()[r - k * per];
      p[row.index] += row.sign * lam_rows_[r];
    }
    // p is p[k+1]: A[k]' p (for p[k]) and B[k]' p (for dL/du[k]).
    model.stepAdjoint(&stages_[stages * k], U_.segment<kNu>(kNu * k), p, ap, bp);
    Vector4 dl = bp + problem_.rDiag().cwiseProduct(U_.segment<kNu>(kNu * k) -
                                                    u_target_.segment<kNu>(kNu * k));
    for (int i = 0; i < kNu; ++i) {
      const int j = kNu * k + i;
      dl[i] += lam_rows_[ns + j] - lam_rows_[ns + n + j];
      grad_[j] = dl[i];
      const double scale = diag_[j] * (problem_.UMax()[j] - problem_.UMin()[j]);
      const double ratio = std::fabs(dl[i]) / scale;
      if (ratio > worst) worst = ratio, worst_i = j;
    }
    if (worst > give_up) break;  // rejected below on stationarity (give_up >= eps)
  }
  // A NaN in the gradient would pass the comparisons above unseen (a corrupt element, a
  // fuzz find): not valid. After a stop part of grad_ is an earlier test's.
  if (!(worst > give_up) && !allFiniteFast(grad_)) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  report.stationarity = worst;
  if (!(worst <= v.eps)) {
    report.result = CheckResult::kStationarity;
    report.row = worst_i;
    report.value = worst;
    return false;
  }
  if (!(comp <= v.delta)) {
    report.result = CheckResult::kComplementarity;
    report.row = comp_row;
    report.value = comp;
    return false;
  }
  if (!(report.max_g <= v.tol_g)) {
    report.result = CheckResult::kInfeasibleRollout;
    report.value = report.max_g;
    return false;
  }
  report.result = CheckResult::kValid;
  return true;
}

bool ValidityChecker::check(const TableElement& e, const Vector12& x0,
                            const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                            KktReport& report) {
  theta(e, x0, refs, d);
  if (!linearTest(e, report)) return false;
  return nonlinearTest(e, x0, refs, d, report);
}

Vector4 ValidityChecker::control(const TableElement& e) const {
  Vector4 u;
  if (grad_of_ == &e) {  // the nonlinear test's Ubar: the same sums, formed already
    for (int j = 0; j < kNu; ++j) u[j] = e.U[j] + ubar_[j];
  } else {
    // The first input's rows as computeUbar() forms them (K's rows are the free inputs').
    const int ns = problem_.numStateRows(), n = problem_.numInputs();
    const int nl = static_cast<int>(theta_law_.size());
    bool pinned[kNu] = {false, false, false, false};
    for (int r : e.active) {
      const int j = r - ns;
      if (j >= 0 && (j < n ? j : j - n) < kNu) pinned[j < n ? j : j - n] = true;
    }
    for (int j = 0, row = 0; j < kNu; ++j) {
      const double kv = pinned[j] ? 0.0 : floatDot(e.K.row(row++).data(), theta_law_.data(), nl);
      u[j] = e.U[j] + (kv + e.k[j]);
    }
  }
  // The law is the first-order expansion of the NLP's solution about theta = 0; away from 0
  // its input leaves a Lagrangian gradient (the one the stationarity test bounds), and its
  // error is systematic where the solution curves (the thrust that holds altitude at a tilt
  // grows like 1 / cos). The element's reduced inverse Hessian turns that gradient into the
  // Newton correction, for the cost of one 4 x 4N product (float rows, double sums).
  if (grad_of_ == &e && problem_.settings().validity.newton_step && e.newton.rows() == kNu &&
      e.newton.cols() == grad_.size()) {
    double step[kNu];
    floatRowsDot(e.newton.data(), kNu, static_cast<int>(e.newton.cols()), grad_.data(),
                 static_cast<int>(grad_.size()), step);
    // Belt and braces: a step that is not finite (it cannot be from finite rows and a
    // finite gradient short of overflow) is not taken; the law's input flies.
    if (std::isfinite(step[0] + step[1] + step[2] + step[3])) {
      for (int j = 0; j < kNu; ++j) u[j] -= step[j];
      u = u.cwiseMax(problem_.UMin().head<kNu>()).cwiseMin(problem_.UMax().head<kNu>());
    }
  }
  return u;
}

}  // namespace npe

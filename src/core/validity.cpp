#include "npe_control/core/validity.h"

#include "npe_control/core/float_dot.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

namespace npe {
namespace {

// float(x) with subnormal results flushed to 0 (a subnormal operand makes the float-to-double
// conversions of later checks orders of magnitude slower). The anchor's margins cover the
// 1e-38 this loses.
float anchorFloat(double x) {
  const float f = static_cast<float>(x);
  return std::fabs(f) < std::numeric_limits<float>::min() ? 0.0f : f;
}

}  // namespace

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
      force_gain_(p.model().dt() / p.model().mass()),
      xs_(p.horizon() + 1),
      stages_(4 * p.model().substeps() * p.horizon()) {
  const int n = p.numInputs(), m = p.numStateRows() + 2 * n;
  theta_.setZero(thetaSize(p.horizon()));
  lam_.setZero(m);
  ubar_.setZero(n);
  U_.setZero(n);
  lam_rows_.setZero(m);
  diag_.setZero(n);
  kv_.setZero(n);
  z_.setZero(layout_.entries() * p.horizon());
  pinned_.assign(n, 0);
  row_active_.assign(m, 0);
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
  ubar_valid_ = false;
}

void ValidityChecker::computeUbar(const TableElement& e) {
  // Free inputs from K's rows (in input order), pinned ones k_j.
  const int n = static_cast<int>(e.k.size()), nt = static_cast<int>(theta_.size());
  floatRowsDot(e.K.data(), static_cast<int>(e.K.rows()), nt, theta_.data(), nt, kv_.data());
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
  if (e.thetaSize() != theta_.size() || e.horizon() != problem_.horizon() ||
      !e.screeningPrepared() || e.x_nom.size() != z_.size()) {
    report.result = CheckResult::kMismatch;
    return false;
  }
  if (!theta_.allFinite()) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int per = problem_.rowsPerStep(), ne = layout_.entries(), nt = e.thetaSize();
  const int na = static_cast<int>(e.active.size()), nd0 = thetaDisturbanceOffset(N);
  const Eigen::VectorXd& u_min = problem_.UMin();
  const Eigen::VectorXd& u_max = problem_.UMax();
  pinnedInputs(e, ns, pinned_);
  for (int r : e.active) row_active_[r] = 1;
  struct ClearRows {  // row_active_ back to all zero on every return
    std::vector<char>& rows;
    const std::vector<int>& active;
    ~ClearRows() {
      for (int r : active) rows[r] = 0;
    }
  } clear_rows{row_active_, e.active};

  // Each quantity (multiplier, input, state entry) of the float law is within dev |(theta,
  // 1)| of the double law's (TableElement::dev_*): it passes only with that much to spare,
  // plus a margin for the rounding of both evaluations (norm: the quantity's gradient norm).
  const double tn = theta_.norm(), rho = std::sqrt(tn * tn + 1.0);
  auto guard = [&](double magnitude, double norm, float dev) {
    return static_cast<double>(dev) * rho + 1e-10 * (1.0 + magnitude + norm * tn);
  };
  // Bound screening (TableElement::Screening): from the anchor's value a (a float, hence the
  // 2^-23 |a|) and the gradient norm g, a - g reach bounds the value from below and
  // a + g reach from above, reach >= |theta - theta at anchoring|. A quantity whose bounds
  // pass (less the guard) passes unevaluated; every decision is the full evaluation's.
  TableElement::Screening& sc = e.screen;
  const bool screened = sc.anchored;
  double reach = 0.0;
  if (screened) {
    double s = 0.0;
    for (int j = 0; j < nt; ++j) {
      const double dj = theta_[j] - static_cast<double>(sc.theta[j]);
      s += dj * dj;
    }
    reach = std::sqrt(s) * (1.0 + 1e-12) + sc.theta_offset + 1e-12 * (1.0 + tn + sc.theta_norm);
  }
  auto low = [&](float a, float g) {
    return static_cast<double>(a) - 1.2e-7 * std::fabs(a) - static_cast<double>(g) * reach;
  };
  auto high = [&](float a, float g) {
    return static_cast<double>(a) + 1.2e-7 * std::fabs(a) + static_cast<double>(g) * reach;
  };
  rows_evaluated_ = 0;

  // Multipliers first: few rows, and a negative one rejects most elements early.
  for (int i = 0; i < na; ++i) {
    const double g = sc.lnorm[i];
    if (screened) {
      const double lo = low(sc.lam[i], sc.lnorm[i]), hi = high(sc.lam[i], sc.lnorm[i]);
      if (lo - guard(std::max(std::fabs(lo), std::fabs(hi)), g, e.dev_l[i]) >= -v.tol_dual)
        continue;
    }
    ++rows_evaluated_;
    lam_[i] = floatDot(e.L.row(i).data(), theta_.data(), nt) + e.l[i];
    if (lam_[i] - guard(std::fabs(lam_[i]), g, e.dev_l[i]) < -v.tol_dual) {
      report.result = CheckResult::kNegativeMultiplier;
      report.row = e.active[i];
      report.value = lam_[i];
      return false;
    }
  }

  // The inactive state rows (b - s (x_nom + z) >= 0) by their bounds: if all pass, the
  // inputs (U* + Ubar within the bounds; pinned inputs sit on them) are tested one by one,
  // each by its bound or else evaluated, and Ubar is never formed as a whole. Else everything
  // is evaluated below.
  bool states_screened = screened;
  for (int k = 0; k < N && states_screened; ++k)
    for (int i = 0; i < per && states_screened; ++i) {
      if (row_active_[k * per + i]) continue;
      const StateRow& row = problem_.stateRows()[i];
      const int q = ne * k + layout_.row_entry[i];
      const double x_lo = e.x_nom[q] + low(sc.z[q], sc.xnorm[q]);
      const double x_hi = e.x_nom[q] + high(sc.z[q], sc.xnorm[q]);
      const double s = row.sign > 0.0 ? row.bound - x_hi : row.bound + x_lo;
      states_screened =
          s - guard(std::fabs(s) + x_hi - x_lo, sc.xnorm[q], e.dev_x[q]) >= -v.tol_primal;
    }
  if (states_screened) {
    for (int j = 0, row = 0; j < n; ++j) {
      double lo, hi;
      if (pinned_[j]) {
        lo = hi = e.k[j];
      } else {
        lo = low(sc.ubar[j], sc.unorm[j]);
        hi = high(sc.ubar[j], sc.unorm[j]);
        ++row;
      }
      double s_up = u_max[j] - (e.U[j] + hi), s_lo = (e.U[j] + lo) - u_min[j];
      double gd =
          guard(std::max(std::fabs(s_up), std::fabs(s_lo)) + hi - lo, sc.unorm[j], e.dev_u[j]);
      if (s_up - gd >= -v.tol_primal && s_lo - gd >= -v.tol_primal) continue;
      const double ubar =
          (pinned_[j] ? 0.0 : floatDot(e.K.row(row - 1).data(), theta_.data(), nt)) + e.k[j];
      const double u = e.U[j] + ubar;
      s_up = u_max[j] - u;
      s_lo = u - u_min[j];
      gd = guard(std::max(std::fabs(s_up), std::fabs(s_lo)), sc.unorm[j], e.dev_u[j]);
      if (s_up - gd < -v.tol_primal || s_lo - gd < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = s_up < s_lo ? ns + j : ns + n + j;
        report.value = std::min(s_up, s_lo);
        return false;
      }
    }
    return true;
  }

  // Step by step: Ubar of step k (its rows of K), the inputs of step k, then the recursion
  // to step k + 1 and its inactive state rows, so that a rejection at step k evaluates no
  // later step.
  double z[kLinStates];
  for (int i = 0; i < kLinStates; ++i) z[i] = theta_[kLinFirst + i];
  const double* fd = theta_.data() + nd0;  // f_d (3), tau_d (3)
  int row = 0;                             // next row of K
  for (int k = 0; k < N; ++k) {
    int free_k = 0;
    for (int j = kNu * k; j < kNu * (k + 1); ++j) free_k += !pinned_[j];
    floatRowsDot(e.K.data() + static_cast<long>(row) * nt, free_k, nt, theta_.data(), nt,
                 kv_.data() + row);
    for (int j = kNu * k; j < kNu * (k + 1); ++j) {
      ubar_[j] = (pinned_[j] ? 0.0 : kv_[row++]) + e.k[j];
      const double u = e.U[j] + ubar_[j];
      const double s_up = u_max[j] - u, s_lo = u - u_min[j];
      const double gd = guard(std::max(std::fabs(s_up), std::fabs(s_lo)), sc.unorm[j], e.dev_u[j]);
      if (s_up - gd < -v.tol_primal || s_lo - gd < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = s_up < s_lo ? ns + j : ns + n + j;
        report.value = std::min(s_up, s_lo);
        return false;
      }
    }
    // The state rows' recursion (TableElement::lin) on the entries kLinFirst.., in double.
    const float* a = e.lin.data() + kLinFloatsPerStep * k;
    const double u[kNu] = {ubar_[kNu * k], ubar_[kNu * k + 1] + fd[3], ubar_[kNu * k + 2] + fd[4],
                           ubar_[kNu * k + 3] + fd[5]};
    double zn[kLinStates];
    for (int i = 0; i < 3; ++i, a += 10) {
      double s = z[i];
      for (int j = 0; j < 6; ++j) s += static_cast<double>(a[j]) * z[3 + j];
      for (int j = 0; j < kNu; ++j) s += static_cast<double>(a[6 + j]) * u[j];
      zn[i] = s + force_gain_ * fd[i];
    }
    for (int i = 0; i < 3; ++i, a += 9) {
      double s = 0.0;
      for (int j = 0; j < 6; ++j) s += static_cast<double>(a[j]) * z[3 + j];
      for (int j = 0; j < 3; ++j) s += static_cast<double>(a[6 + j]) * u[1 + j];
      zn[3 + i] = s;
    }
    for (int i = 0; i < 3; ++i, a += 6) {
      double s = 0.0;
      for (int j = 0; j < 3; ++j) s += static_cast<double>(a[j]) * z[6 + j];
      for (int j = 0; j < 3; ++j) s += static_cast<double>(a[3 + j]) * u[1 + j];
      zn[6 + i] = s;
    }
    std::copy(zn, zn + kLinStates, z);
    for (int q = 0; q < ne; ++q) z_[ne * k + q] = z[layout_.entry_state[q] - kLinFirst];
    for (int i = 0; i < per; ++i) {
      if (row_active_[k * per + i]) continue;
      ++rows_evaluated_;
      const StateRow& sr = problem_.stateRows()[i];
      const int q = ne * k + layout_.row_entry[i];
      const double s = sr.bound - sr.sign * (static_cast<double>(e.x_nom[q]) + z_[q]);
      if (s - guard(std::fabs(s), sc.xnorm[q], e.dev_x[q]) < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = k * per + i;
        report.value = s;
        return false;
      }
    }
  }
  ubar_valid_ = true;
  // A passing element is likely checked again next tick near here: anchor it at this theta
  // (rounded to float; the offset covers the rounding).
  for (int i = 0; i < nt; ++i) sc.theta[i] = anchorFloat(theta_[i]);
  double off = 0.0, an = 0.0;
  for (int i = 0; i < nt; ++i) {
    const double a = static_cast<double>(sc.theta[i]), dj = theta_[i] - a;
    off += dj * dj;
    an += a * a;
  }
  sc.theta_offset = std::sqrt(off) * (1.0 + 1e-12) + 1e-300;
  sc.theta_norm = std::sqrt(an);
  for (int i = 0; i < na; ++i)
    sc.lam[i] = anchorFloat(floatDot(e.L.row(i).data(), theta_.data(), nt) + e.l[i]);
  for (int j = 0; j < n; ++j) sc.ubar[j] = anchorFloat(ubar_[j]);
  for (int q = 0; q < ne * N; ++q) sc.z[q] = anchorFloat(z_[q]);
  sc.anchored = true;
  return true;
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
  const int na = static_cast<int>(e.active.size()), nt = e.thetaSize();
  for (int i = 0; i < na; ++i)
    lam_rows_[e.active[i]] = floatDot(e.L.row(i).data(), theta_.data(), nt) + e.l[i];
  diag_ = e.diag_h.cast<double>();
  return kktTest(x0, refs, d, report);
}

bool ValidityChecker::nonlinearTestAt(const Eigen::VectorXd& U, const Eigen::VectorXd& lam_rows,
                                      const Eigen::VectorXd& diag_h, const Vector12& x0,
                                      const Eigen::Ref<const Eigen::VectorXd>& refs,
                                      const Vector6& d, KktReport& report) {
  U_ = U;
  lam_rows_ = lam_rows;
  diag_ = diag_h;
  return kktTest(x0, refs, d, report);
}

bool ValidityChecker::kktTest(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                              const Vector6& d, KktReport& report) {
  report = KktReport();
  const ValiditySettings& v = problem_.settings().validity;
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int per = problem_.rowsPerStep();
  // The RK4 stages only (adjoint products below): far cheaper than forming A[k], B[k].
  const QuadrotorModel& model = problem_.model();
  const int stages = 4 * model.substeps();
  xs_[0] = x0;
  for (int k = 0; k < N; ++k)
    model.stepStages(xs_[k], U_.segment<kNu>(kNu * k), xs_[k + 1], &stages_[stages * k], d);
  problem_.stateConstraints(xs_, g_);
  if (!xs_[N].allFinite()) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  report.max_g = g_.maxCoeff();
  for (int i = 0; i < n; ++i)
    report.max_g = std::max({report.max_g, U_[i] - problem_.UMax()[i], problem_.UMin()[i] - U_[i]});
  // Complementarity on every row.
  double comp = 0.0;
  int comp_row = -1;
  for (int r = 0; r < ns; ++r) {
    const double c = std::fabs(lam_rows_[r] * g_[r]);
    if (c > comp) comp = c, comp_row = r;
  }
  for (int i = 0; i < n; ++i) {
    const double cu = std::fabs(lam_rows_[ns + i] * (U_[i] - problem_.UMax()[i]));
    const double cl = std::fabs(lam_rows_[ns + n + i] * (problem_.UMin()[i] - U_[i]));
    if (cu > comp) comp = cu, comp_row = ns + i;
    if (cl > comp) comp = cl, comp_row = ns + n + i;
  }
  report.complementarity = comp;

  // One backward pass for the Lagrangian gradient (doc/formulation.md "Validity"):
  //   p[N] = (Q+Pf) e[N] + Gx[N]' lam_x[N],  dL/du[k] = B[k]' p[k+1] + R (u[k]-u_h) + lam_u,
  //   p[k] = A[k]' p[k+1] + Q e[k] + Gx[k]' lam_x[k],
  // with A[k]' p and B[k]' p as adjoint products through step k's RK4 stages.
  updateTargets(refs, d);
  Vector12 ap = Vector12::Zero();  // A[k+1]' p[k+2] from the previous iteration
  Vector12 p;
  Vector4 bp;
  double worst = 0.0;
  int worst_i = -1;
  for (int k = N - 1; k >= 0; --k) {
    const Vector12 e_k = MpcProblem::stateError(xs_[k + 1], x_target_.segment<kNx>(kNx * k));
    p.noalias() = problem_.weight(k + 1) * e_k;
    p += ap;
    for (int i = 0; i < per; ++i) {
      const StateRow& row = problem_.stateRows()[i];
      p[row.index] += row.sign * lam_rows_[k * per + i];
    }
    // p is p[k+1]: A[k]' p (for p[k]) and B[k]' p (for dL/du[k]).
    model.stepAdjoint(&stages_[stages * k], U_.segment<kNu>(kNu * k), p, ap, bp);
    Vector4 dl = bp + problem_.rDiag().cwiseProduct(U_.segment<kNu>(kNu * k) -
                                                    u_target_.segment<kNu>(kNu * k));
    for (int i = 0; i < kNu; ++i) {
      const int j = kNu * k + i;
      dl[i] += lam_rows_[ns + j] - lam_rows_[ns + n + j];
      const double scale = diag_[j] * (problem_.UMax()[j] - problem_.UMin()[j]);
      const double ratio = std::fabs(dl[i]) / scale;
      if (ratio > worst) worst = ratio, worst_i = j;
    }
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
  // The first input's rows as computeUbar() forms them (K's rows are the free inputs').
  const int ns = problem_.numStateRows(), n = problem_.numInputs(), nt = e.thetaSize();
  bool pinned[kNu] = {false, false, false, false};
  for (int r : e.active) {
    const int j = r - ns;
    if (j >= 0 && (j < n ? j : j - n) < kNu) pinned[j < n ? j : j - n] = true;
  }
  Vector4 u;
  for (int j = 0, row = 0; j < kNu; ++j) {
    const double kv = pinned[j] ? 0.0 : floatDot(e.K.row(row++).data(), theta_.data(), nt);
    u[j] = e.U[j] + (kv + e.k[j]);
  }
  return u;
}

}  // namespace npe

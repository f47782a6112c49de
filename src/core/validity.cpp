#include "npe_control/core/validity.h"

#include <cmath>
#include <cstring>

namespace npe {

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
    : problem_(p), xs_(p.horizon() + 1), stages_(4 * p.model().substeps() * p.horizon()) {
  const int n = p.numInputs(), m = p.numStateRows() + 2 * n;
  theta_.setZero(thetaSize(p.horizon()));
  lam_.setZero(m);
  ubar_.setZero(n);
  U_.setZero(n);
  grad_.setZero(n);
  lam_rows_.setZero(m);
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
  grad_of_ = nullptr;
}

bool ValidityChecker::linearTest(const TableElement& e, KktReport& report) {
  const ValiditySettings& v = problem_.settings().validity;
  report = KktReport();
  if (e.thetaSize() != theta_.size() || e.horizon() != problem_.horizon()) {
    report.result = CheckResult::kMismatch;
    return false;
  }
  if (!theta_.allFinite()) {
    report.result = CheckResult::kNonFinite;
    return false;
  }
  // Bound screening (TableElement::Screening): with the anchor's values a_i and row norms
  // n_i, a_i - n_i |theta - theta_a| bounds row i's value from below; a row whose bound clears
  // its tolerance (with a margin for the rounding of a_i, n_i and the distance) passes
  // unevaluated, any other row is evaluated exactly. So every decision, and the row a
  // rejection reports, is the full evaluation's.
  TableElement::Screening& sc = e.screen;
  const bool screened = e.screeningPrepared() && sc.anchored;
  double dist = 0.0, rounding = 0.0;
  if (screened) {
    dist = (theta_ - sc.theta).norm();
    rounding = 1e-12 * (1.0 + theta_.norm() + sc.theta_norm);
  }
  rows_evaluated_ = 0;
  // First row i of M theta + c below `bound` (its value in `value`), or -1; rows that the
  // bound clears are skipped.
  auto firstBelowScreened = [&](const TableElement::RowMatrix& M, const Eigen::VectorXd& c,
                                const Eigen::VectorXd& anchor, const Eigen::VectorXd& norms,
                                double bound, double& value) {
    const int rows = static_cast<int>(M.rows());
    for (int i = 0; i < rows; ++i) {
      if (screened &&
          anchor[i] - norms[i] * (dist + rounding) - 1e-12 * (1.0 + std::fabs(anchor[i])) >= bound)
        continue;
      ++rows_evaluated_;
      value = M.row(i).dot(theta_) + c[i];
      if (value < bound) return i;
    }
    return -1;
  };
  // Multipliers first: few rows, and a negative one rejects most elements early.
  double value = 0.0;
  const int neg_lam = firstBelowScreened(e.L, e.l, sc.lam, sc.lnorm, -v.tol_dual, value);
  if (neg_lam >= 0) {
    report.result = CheckResult::kNegativeMultiplier;
    report.row = e.active[neg_lam];
    report.value = value;
    return false;
  }
  // Input rows: U* + Ubar(theta) within the bounds (active input rows sit on them).
  ubar_.noalias() = e.K * theta_;
  ubar_ += e.k;
  ubar_valid_ = true;
  const int n = problem_.numInputs(), ns = problem_.numStateRows();
  for (int j = 0; j < n; ++j) {
    const double u = e.U[j] + ubar_[j];
    const double s_up = problem_.UMax()[j] - u, s_lo = u - problem_.UMin()[j];
    if (s_up < -v.tol_primal || s_lo < -v.tol_primal) {
      report.result = CheckResult::kNegativeSlack;
      report.row = s_up < s_lo ? ns + j : ns + n + j;
      report.value = std::min(s_up, s_lo);
      return false;
    }
  }
  // Inactive state rows.
  const int neg_slack = firstBelowScreened(e.S, e.s0, sc.slack, sc.snorm, -v.tol_primal, value);
  if (neg_slack >= 0) {
    report.result = CheckResult::kNegativeSlack;
    report.row = e.inactive[neg_slack];
    report.value = value;
    return false;
  }
  // A passing element is likely checked again next tick near here: anchor it at this theta
  // when it has none or when the old anchor no longer screened most rows (a full evaluation,
  // the cost every check had without screening).
  if (e.screeningPrepared() && (!sc.anchored || 4 * rows_evaluated_ > e.L.rows() + e.S.rows())) {
    sc.theta = theta_;
    sc.theta_norm = theta_.norm();
    sc.lam.noalias() = e.L * theta_;
    sc.lam += e.l;
    sc.slack.noalias() = e.S * theta_;
    sc.slack += e.s0;
    sc.anchored = true;
  }
  return true;
}

bool ValidityChecker::nonlinearTest(const TableElement& e, const Vector12& x0,
                                    const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                    KktReport& report) {
  const ValiditySettings& v = problem_.settings().validity;
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int per = problem_.rowsPerStep();
  // U = U* + Ubar(theta) (Ubar from the linear test when it ran on this theta).
  if (!ubar_valid_) {
    ubar_.noalias() = e.K * theta_;
    ubar_ += e.k;
  }
  U_ = e.U + ubar_;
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
  // Multipliers of all rows: L theta + l on the active rows, 0 elsewhere.
  lam_rows_.setZero();
  const int na = static_cast<int>(e.active.size());
  for (int i = 0; i < na; ++i) lam_rows_[e.active[i]] = e.L.row(i).dot(theta_) + e.l[i];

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
      grad_[j] = dl[i];
      const double scale = e.diag_h[j] * (problem_.UMax()[j] - problem_.UMin()[j]);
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
  grad_of_ = &e;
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
  Vector4 u = e.U.head<kNu>() + e.k.head<kNu>();
  u.noalias() += e.K.topRows<kNu>() * theta_;
  // The law is the first-order expansion of the NLP's solution about theta = 0; away from 0
  // its input leaves a Lagrangian gradient (the one the stationarity test bounds), and its
  // error is systematic where the solution curves (the thrust that holds altitude at a tilt
  // grows like 1 / cos). The element's reduced inverse Hessian turns that gradient into the
  // Newton correction, for the cost of one 4 x 4N product.
  if (grad_of_ == &e && problem_.settings().validity.newton_step &&
      e.newton.cols() == grad_.size()) {
    u.noalias() -= e.newton * grad_;
    u = u.cwiseMax(problem_.UMin().head<kNu>()).cwiseMin(problem_.UMax().head<kNu>());
  }
  return u;
}

}  // namespace npe

#include "npe_control/core/local_law.h"

#include "npe_control/core/finite.h"
#include "npe_control/core/timing.h"

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>

namespace npe {

const char* toString(BuildStatus s) {
  switch (s) {
    case BuildStatus::kOk:
      return "ok";
    case BuildStatus::kQpFailed:
      return "local_qp_failed";
    case BuildStatus::kNotStationary:
      return "nlp_not_stationary";
    case BuildStatus::kSingular:
      return "singular_kkt";
    case BuildStatus::kNonFinite:
      return "non_finite_law";
  }
  return "unknown";
}

void computeTheta(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                  const Vector6& d, const Vector12& x0_nominal,
                  const Eigen::Ref<const Eigen::VectorXd>& refs_nominal, const Vector6& d_nominal,
                  Eigen::Ref<Eigen::VectorXd> theta) {
  theta.head<kNx>() = MpcProblem::stateError(x0, x0_nominal);
  const int n = static_cast<int>(refs_nominal.size()) / kNx;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < kRefPerStep; ++j) {
      const int i = kNx * k + kRefIndex[j];
      const double dr = refs[i] - refs_nominal[i];
      theta[kNx + kRefPerStep * k + j] = kRefIndex[j] == kYaw ? wrapAngle(dr) : dr;
    }
  theta.segment<kNd>(thetaDisturbanceOffset(n)) = d - d_nominal;
}

ElementBuilder::ElementBuilder(const MpcProblem& problem)
    : problem_(problem),
      qp_(problem.numInputs(), problem.numStateRows() + 2 * problem.numInputs(),
          QpSettings{problem.settings().qp.max_iterations, problem.settings().qp.tolerance}) {
  qp_data_.resize(problem);
}

void ElementBuilder::setQpMaxIterations(int iterations) {
  QpSettings qs = qp_.settings();
  qs.max_iterations = iterations;
  qp_.setSettings(qs);
}

bool ElementBuilder::build(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
                           const Eigen::VectorXd& U, TableElement& e, BuildInfo& info) {
  info = BuildInfo();
  auto start = std::chrono::steady_clock::now();
  const int N = problem_.horizon(), n = problem_.numInputs();
  const int nt = thetaSize(N), nd0 = thetaDisturbanceOffset(N);
  buildLocalQp(problem_, x0, refs, d, U, qp_data_);
  if (inject_infeasible_) {
    // Ubar_0 <= -1 and -Ubar_0 <= -1: no Ubar satisfies both.
    const int ns = problem_.numStateRows();
    qp_data_.gamma0[ns] = -1.0;
    qp_data_.gamma0[ns + n] = -1.0;
  }
  const LocalQp& q = qp_data_;
  info.qp_status = qp_.solve(q.H, q.h0, q.Gamma, q.gamma0);
  info.qp_iterations = qp_.info().iterations;
  info.local_qp_ms = elapsedMs(start);
  if (info.qp_status != QpStatus::kOptimal) {
    info.status = BuildStatus::kQpFailed;
    return false;
  }
  info.ubar0_inf = qp_.solution().cwiseAbs().maxCoeff();
  if (info.ubar0_inf > problem_.settings().nlp.accept_max_ubar) {
    info.status = BuildStatus::kNotStationary;
    return false;
  }
  start = std::chrono::steady_clock::now();

  // The law is computed in the reversed variable order P (P U = [u(N-1) .. u0]): with the
  // Cholesky factor Lr of P H P, a right-hand side that is zero below row c_k in the natural
  // order is zero above row 4 N - c_k after P, and so is Lr^-1 of it: the forward solve runs
  // over the trailing c_k rows only. The columns of h_theta for the reference of step k + 1
  // (0-based block k) have c_k = 4 (k + 2): by causality its position and velocity enter the
  // cost of the states from step k + 1 on, which inputs 0..k move, and its velocity also
  // enters the acceleration of step k + 2 (MpcProblem::accelSteps), moved by input k + 1. With Y =
  // Lr^-1 P h_theta, Z = Lr^-1 P Ga':
  //   lam = -(Z' Z)^-1 (gamma_a + Z' Y),  U = -P Lr^-T (Y + Z lam),
  // the KKT of the active rows (H U + Ga' lam = -h(theta), Ga U = gamma_a(theta)) with
  // Z' Z = Ga H^-1 Ga' and Z' Y = Ga H^-1 h_theta.
  hrev_ = q.H.reverse();
  llt_.compute(hrev_);
  if (llt_.info() != Eigen::Success) {
    info.status = BuildStatus::kSingular;
    return false;
  }
  const auto lr = llt_.matrixL();
  const Eigen::MatrixXd& lr_dense = llt_.matrixLLT();
  // Columns of Y: [x0 (12) | r (7 per step) | d (6) | constant], as theta plus the constant
  // part.
  y_.resize(n, nt + 1);
  y_.leftCols<kNx>() = q.Hx.colwise().reverse();
  y_.middleCols<kNd>(nd0) = q.Hd.colwise().reverse();
  y_.col(nt) = q.h0.reverse();
  for (int k = 0; k < N; ++k) {
    const int c = std::min(kNu * (k + 2), n), col = kNx + kRefPerStep * k;
    y_.block(0, col, n - c, kRefPerStep).setZero();
    for (int j = 0; j < kRefPerStep; ++j)
      y_.col(col + j).tail(c) = q.Hr.col(kNx * k + kRefIndex[j]).head(c).reverse();
    lr_dense.bottomRightCorner(c, c).triangularView<Eigen::Lower>().solveInPlace(
        y_.block(n - c, col, c, kRefPerStep));
  }
  lr.solveInPlace(y_.leftCols<kNx>());
  lr.solveInPlace(y_.middleCols<kNd>(nd0));
  lr.solveInPlace(y_.col(nt));

  std::vector<int> active = qp_.activeSet();
  Eigen::MatrixXd& z = z_;
  Eigen::LDLT<Eigen::MatrixXd>& mf = mf_;
  auto factorActive = [&]() {
    const int na = static_cast<int>(active.size());
    if (na == 0) {  // Eigen's triangular solve takes &rhs(0, 0) even of an empty rhs (UBSan)
      z.resize(n, 0);
      return true;
    }
    z.resize(n, na);
    for (int i = 0; i < na; ++i) z.col(i) = q.Gamma.row(active[i]).reverse().transpose();
    lr.solveInPlace(z);
    m_.resize(na, na);
    m_.noalias() = z.transpose() * z;
    mf.compute(m_);
    const double dmax = mf.vectorD().cwiseAbs().maxCoeff();
    return mf.info() == Eigen::Success && mf.vectorD().minCoeff() > 1e-12 * dmax;
  };
  if (!factorActive()) {
    // Linearly dependent active rows (the paper points to Bemporad et al.): keep rows
    // greedily in the QP's order while they stay independent, drop the others.
    const std::vector<int> all = active;
    active.clear();
    Eigen::MatrixXd rows(static_cast<int>(all.size()), n);
    int count = 0;
    for (int r : all) {
      rows.row(count) = q.Gamma.row(r);
      Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(rows.topRows(count + 1).transpose());
      qr.setThreshold(1e-9);
      if (qr.rank() == count + 1) {
        active.push_back(r);
        ++count;
      } else {
        ++info.dropped_rows;
      }
    }
    if (!factorActive()) {
      info.status = BuildStatus::kSingular;
      return false;
    }
  }
  const int na = static_cast<int>(active.size());
  info.active_rows = na;
  // gamma_a(theta) = gamma0_a + Gx0_a xbar0 + Gd0_a dbar: no reference columns.
  lam_.resize(na, nt + 1);
  if (na > 0) {
    for (int i = 0; i < na; ++i) {
      const int r = active[i];
      lam_.row(i).head<kNx>() = q.Gx0.row(r);
      lam_.row(i).segment(kNx, nd0 - kNx).setZero();
      lam_.row(i).segment<kNd>(nd0) = q.Gd0.row(r);
      lam_(i, nt) = q.gamma0[r];
    }
    lam_.noalias() += z.transpose() * y_;
    mf.solveInPlace(lam_);
    lam_ = -lam_;
    y_.noalias() += z * lam_;
  }
  llt_.matrixU().solveInPlace(y_);
  u_all_ = -y_.colwise().reverse();

  // Newton rows: H^-1 - H^-1 Ga' (Ga H^-1 Ga')^-1 Ga H^-1 (= Z (Z' H Z)^-1 Z') is symmetric,
  // so its first kNu rows are its columns for e_0..e_3: in the reversed order the unit
  // vectors e_{n-1-j}, through the same factors as the law's columns.
  newton_.setZero(n, kNu);
  for (int j = 0; j < kNu; ++j) newton_(n - 1 - j, j) = 1.0;
  lr.solveInPlace(newton_);
  if (na > 0) {
    nz_.noalias() = z.transpose() * newton_;
    mf.solveInPlace(nz_);
    newton_.noalias() -= z * nz_;
  }
  llt_.matrixU().solveInPlace(newton_);

  e.x0 = x0;
  e.refs = refs;
  e.d = d;
  e.U = U;
  e.K = u_all_.leftCols(nt);
  e.k = u_all_.col(nt);
  e.active = active;
  e.L = lam_.leftCols(nt);
  e.l = lam_.col(nt);
  e.inactive.clear();
  std::vector<char> is_active(q.numRows(), 0);
  for (int r : active) is_active[r] = 1;
  for (int r = 0; r < q.numRows(); ++r)
    if (!is_active[r]) e.inactive.push_back(r);
  const int ns = problem_.numStateRows(), per = problem_.rowsPerStep();
  const int ni_state = static_cast<int>(std::lower_bound(e.inactive.begin(), e.inactive.end(), ns) -
                                        e.inactive.begin());
  e.S.resize(ni_state, nt);
  e.s0.resize(ni_state);
  // s_r(theta) = gamma_r(theta) - Gamma_r (K theta + k), Gamma_r = sign * BB row
  // (12 k + index): the state rows come in +- pairs on the same state entry, and block row
  // k of BB is zero beyond 4 (k + 1) columns, so BB u_all is formed once per (step, state
  // entry) over the nonzero columns only.
  bbu_.resize(kNx * N, nt + 1);
  std::vector<char> needed(kNx, 0);
  for (const StateRow& row : problem_.stateRows()) needed[row.index] = 1;
  for (int k = 0; k < N; ++k) {
    const int c = kNu * (k + 1);
    for (int idx = 0; idx < kNx; ++idx)
      if (needed[idx])
        bbu_.row(kNx * k + idx).noalias() = q.BB.row(kNx * k + idx).head(c) * u_all_.topRows(c);
  }
  for (int i = 0; i < ni_state; ++i) {
    const int r = e.inactive[i];
    const StateRow& row = problem_.stateRows()[r % per];
    const auto gk = bbu_.row(kNx * (r / per) + row.index);
    e.S.row(i).head<kNx>() = q.Gx0.row(r) - row.sign * gk.head<kNx>();
    e.S.row(i).segment(kNx, nd0 - kNx) = -row.sign * gk.segment(kNx, nd0 - kNx);
    e.S.row(i).segment<kNd>(nd0) = q.Gd0.row(r) - row.sign * gk.segment<kNd>(nd0);
    e.s0[i] = q.gamma0[r] - row.sign * gk(nt);
  }
  e.diag_h = q.H.diagonal();
  e.newton = newton_.colwise().reverse().transpose();
  info.law_ms = elapsedMs(start);
  if (!allFiniteFast(e.K) || !allFiniteFast(e.k) || !allFiniteFast(e.L) || !allFiniteFast(e.l) ||
      !allFiniteFast(e.S) || !allFiniteFast(e.s0) || !allFiniteFast(e.newton)) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }
  e.prepareScreening();
  return true;
}

void TableElement::prepareScreening() {
  screen.lnorm = L.rowwise().norm();
  screen.snorm = S.rowwise().norm();
  screen.theta.setZero(K.cols());
  screen.lam.setZero(L.rows());
  screen.slack.setZero(S.rows());
  screen.theta_norm = 0.0;
  screen.anchored = false;
}

}  // namespace npe

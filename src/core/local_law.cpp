#include "npe_control/core/local_law.h"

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
                  const Vector12& x0_nominal, const Eigen::Ref<const Eigen::VectorXd>& refs_nominal,
                  Eigen::Ref<Eigen::VectorXd> theta) {
  theta.head<kNx>() = MpcProblem::stateError(x0, x0_nominal);
  const int n = static_cast<int>(refs_nominal.size()) / kNx;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < kRefPerStep; ++j) {
      const int i = kNx * k + kRefIndex[j];
      const double d = refs[i] - refs_nominal[i];
      theta[kNx + kRefPerStep * k + j] = kRefIndex[j] == kYaw ? wrapAngle(d) : d;
    }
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

bool ElementBuilder::build(const Vector12& x0, const Eigen::VectorXd& refs,
                           const Eigen::VectorXd& U, TableElement& e, BuildInfo& info) {
  info = BuildInfo();
  auto start = std::chrono::steady_clock::now();
  const int N = problem_.horizon(), n = problem_.numInputs();
  const int nt = thetaSize(N);
  buildLocalQp(problem_, x0, refs, U, qp_data_);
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

  // theta-derivatives of h and gamma in the reduced theta: [x0 (12) | r (7 per step)].
  Eigen::MatrixXd h_theta(n, nt + 1), g_theta(q.numRows(), nt + 1);
  h_theta.leftCols<kNx>() = q.Hx;
  g_theta.setZero();
  g_theta.leftCols<kNx>() = q.Gx0;
  for (int k = 0; k < N; ++k)
    for (int j = 0; j < kRefPerStep; ++j)
      h_theta.col(kNx + kRefPerStep * k + j) = q.Hr.col(kNx * k + kRefIndex[j]);
  h_theta.col(nt) = q.h0;  // last column: the constant part
  g_theta.col(nt) = q.gamma0;

  // KKT of the active rows, affine in theta:  H U + Ga' lam = -h(theta), Ga U = gamma_a(theta).
  //   lam = -(Ga H^-1 Ga')^-1 (gamma_a + Ga H^-1 h),  U = -H^-1 (h + Ga' lam).
  const Eigen::LLT<Eigen::MatrixXd> llt(q.H);
  if (llt.info() != Eigen::Success) {
    info.status = BuildStatus::kSingular;
    return false;
  }
  const Eigen::MatrixXd hinv_h = llt.solve(h_theta);  // n x (nt+1)
  std::vector<int> active = qp_.activeSet();
  Eigen::MatrixXd ga, hinv_gat, m;
  Eigen::LDLT<Eigen::MatrixXd> mf;
  auto factorActive = [&]() {
    const int na = static_cast<int>(active.size());
    if (na == 0) {  // Eigen's triangular solve takes &rhs(0, 0) even of an empty rhs (UBSan)
      ga.resize(0, n);
      hinv_gat.resize(n, 0);
      m.resize(0, 0);
      return true;
    }
    ga.resize(na, n);
    for (int i = 0; i < na; ++i) ga.row(i) = q.Gamma.row(active[i]);
    hinv_gat = llt.solve(ga.transpose());
    m = ga * hinv_gat;
    if (na == 0) return true;
    mf.compute(m);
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
  Eigen::MatrixXd gamma_a(na, nt + 1);
  for (int i = 0; i < na; ++i) gamma_a.row(i) = g_theta.row(active[i]);
  Eigen::MatrixXd lam_all(na, nt + 1);
  if (na > 0) lam_all = -mf.solve(gamma_a + ga * hinv_h);
  Eigen::MatrixXd u_all = -hinv_h;
  if (na > 0) u_all.noalias() -= hinv_gat * lam_all;

  e.x0 = x0;
  e.refs = refs;
  e.U = U;
  e.K = u_all.leftCols(nt);
  e.k = u_all.col(nt);
  e.active = active;
  e.L = lam_all.leftCols(nt);
  e.l = lam_all.col(nt);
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
  Eigen::MatrixXd bbu(kNx * N, nt + 1);
  std::vector<char> needed(kNx, 0);
  for (const StateRow& row : problem_.stateRows()) needed[row.index] = 1;
  for (int k = 0; k < N; ++k) {
    const int c = kNu * (k + 1);
    for (int idx = 0; idx < kNx; ++idx)
      if (needed[idx])
        bbu.row(kNx * k + idx).noalias() = q.BB.row(kNx * k + idx).head(c) * u_all.topRows(c);
  }
  for (int i = 0; i < ni_state; ++i) {
    const int r = e.inactive[i];
    const StateRow& row = problem_.stateRows()[r % per];
    const auto gk = bbu.row(kNx * (r / per) + row.index);
    e.S.row(i) = g_theta.row(r).head(nt) - row.sign * gk.head(nt);
    e.s0[i] = g_theta(r, nt) - row.sign * gk(nt);
  }
  e.diag_h = q.H.diagonal();
  info.law_ms = elapsedMs(start);
  if (!e.K.allFinite() || !e.k.allFinite() || !e.L.allFinite() || !e.l.allFinite() ||
      !e.S.allFinite() || !e.s0.allFinite()) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }
  return true;
}

}  // namespace npe

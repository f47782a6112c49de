#include "npe_control/core/local_qp.h"

namespace npe {

void LocalQp::resize(const MpcProblem& p) {
  const int n = p.numInputs(), nx = kNx * p.horizon();
  const int m = p.numStateRows() + 2 * n;
  AA.setZero(nx, kNx);
  BB.setZero(nx, n);
  H.setZero(n, n);
  h0.setZero(n);
  Hx.setZero(n, kNx);
  Hr.setZero(n, nx);
  Gamma.setZero(m, n);
  gamma0.setZero(m);
  Gx0.setZero(m, kNx);
  nominal.resize(p.horizon());
}

void buildLocalQp(const MpcProblem& p, const Vector12& x0, const Eigen::VectorXd& refs,
                  const Eigen::VectorXd& U, LocalQp& qp) {
  const int N = p.horizon(), n = p.numInputs(), ns = p.numStateRows(), per = p.rowsPerStep();
  if (qp.H.rows() != n || qp.Gamma.rows() != ns + 2 * n) qp.resize(p);
  rolloutJacobians(p.model(), x0, U, qp.nominal);
  condense(qp.nominal, qp.AA, qp.BB);

  // QQ BB and QQ E*, block by block (QQ is block diagonal). Block row k of BB is zero
  // beyond its first 4 (k + 1) columns (causality), so every product below is restricted
  // to those columns: H = sum_k BB_k' W_k BB_k costs about a third of the dense product.
  Eigen::MatrixXd qbb = Eigen::MatrixXd::Zero(kNx * N, n);
  Eigen::VectorXd qe(kNx * N);
  qp.H.setZero();
  qp.h0.setZero();
  qp.Hx.setZero();
  for (int k = 0; k < N; ++k) {
    const int c = kNu * (k + 1);
    const Matrix12& w = p.weight(k + 1);
    const auto bb_k = qp.BB.block(kNx * k, 0, kNx, c);
    auto qbb_k = qbb.block(kNx * k, 0, kNx, c);
    qbb_k.noalias() = w * bb_k;
    qe.segment<kNx>(kNx * k).noalias() =
        w * MpcProblem::stateError(qp.nominal.x[k + 1], refs.segment<kNx>(kNx * k));
    qp.H.topLeftCorner(c, c).noalias() += bb_k.transpose() * qbb_k;
    qp.h0.head(c).noalias() += bb_k.transpose() * qe.segment<kNx>(kNx * k);
    qp.Hx.topRows(c).noalias() += qbb_k.transpose() * qp.AA.middleRows<kNx>(kNx * k);
  }
  qp.H.diagonal() += p.rDiag().replicate(N, 1);
  qp.H = 0.5 * (qp.H + qp.H.transpose()).eval();
  qp.h0.array() += (p.rDiag().replicate(N, 1).array() * (U - p.UHover()).array());
  qp.Hr = -qbb.transpose();

  // State rows: sign * (x*[k+1] + AA_k xbar0 + BB_k Ubar)[index] <= bound.
  for (int k = 0; k < N; ++k) {
    for (int i = 0; i < per; ++i) {
      const StateRow& row = p.stateRows()[i];
      const int r = k * per + i, sr = kNx * k + row.index;
      qp.Gamma.row(r) = row.sign * qp.BB.row(sr);
      qp.gamma0[r] = row.bound - row.sign * qp.nominal.x[k + 1][row.index];
      qp.Gx0.row(r) = -row.sign * qp.AA.row(sr);
    }
  }
  qp.Gamma.middleRows(ns, n).setIdentity();
  qp.Gamma.middleRows(ns + n, n) = -Eigen::MatrixXd::Identity(n, n);
  qp.gamma0.segment(ns, n) = p.UMax() - U;
  qp.gamma0.segment(ns + n, n) = U - p.UMin();
  qp.Gx0.bottomRows(2 * n).setZero();
}

}  // namespace npe

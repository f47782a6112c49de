#include "npe_control/core/local_qp.h"

#include <algorithm>
#include <cmath>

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
  DD.setZero(nx, kNd);
  Hd.setZero(n, kNd);
  Gd0.setZero(m, kNd);
  nominal.resize(p.horizon());
}

void buildLocalQp(const MpcProblem& p, const Vector12& x0, const Eigen::VectorXd& refs,
                  const Vector6& d, const Eigen::VectorXd& U, LocalQp& qp) {
  const int N = p.horizon(), n = p.numInputs(), ns = p.numStateRows(), per = p.rowsPerStep();
  if (qp.H.rows() != n || qp.Gamma.rows() != ns + 2 * n) qp.resize(p);
  rolloutJacobians(p.model(), x0, U, qp.nominal, d);
  condense(qp.nominal, qp.AA, qp.BB);
  condenseDisturbance(p.model(), qp.nominal, qp.DD);

  // Block row k of BB is zero beyond its first 4 (k + 1) columns (causality), and QQ is
  // block diagonal, so every product below is restricted to those columns. Hr = -(QQ BB)'
  // is written block by block (rows 4 (k + 1) .. 4N of block column k stay zero) and serves
  // as -BB' W_k in the sums; H is accumulated in its lower triangle only (it is symmetric)
  // and mirrored once at the end.
  qp.H.setZero();
  qp.h0.setZero();
  qp.Hx.setZero();
  qp.Hd.setZero();
  const double yaw_n = MpcProblem::terminalYaw(refs);
  const Matrix12 w_n = p.terminalWeight(yaw_n);
  for (int k = 0; k < N; ++k) {
    const int c = kNu * (k + 1);
    const Matrix12& w = k + 1 < N ? p.weight(k + 1) : w_n;
    const auto bb_k = qp.BB.block(kNx * k, 0, kNx, c);
    auto hr_k = qp.Hr.block(0, kNx * k, c, kNx);
    // W_k = Q is diagonal before the last step (Q + Pf is not): a column scaling then, which
    // gives the product's values bit for bit.
    bool diagonal = true;
    for (int j = 0; j < kNx && diagonal; ++j)
      for (int i = 0; i < kNx && diagonal; ++i) diagonal = i == j || w(i, j) == 0.0;
    if (diagonal)
      hr_k = -(bb_k.transpose() * w.diagonal().asDiagonal());
    else
      hr_k.noalias() = -(bb_k.transpose() * w.transpose());
    qp.Hr.block(c, kNx * k, n - c, kNx).setZero();
    const Vector12 e_k = MpcProblem::stateError(qp.nominal.x[k + 1], p.reference(refs, k + 1, d));
    qp.h0.head(c).noalias() -= hr_k * e_k;
    qp.Hx.topRows(c).noalias() -= hr_k * qp.AA.middleRows<kNx>(kNx * k);
    qp.Hd.topRows(c).noalias() -= hr_k * qp.DD.middleRows<kNx>(kNx * k);
    qp.H.topLeftCorner(c, c).triangularView<Eigen::Lower>() -= hr_k * bb_k;
    // W_N turns with the last reference's yaw: dh/d yaw_N = BB_N' (dW_N / d yaw_N) e_N too.
    if (k + 1 == N)
      qp.Hr.col(kNx * k + kYaw).noalias() +=
          bb_k.transpose() *
          p.terminalWeightYawDerivativeTimes(e_k, std::cos(yaw_n), std::sin(yaw_n));
  }
  qp.H.diagonal() += p.rDiag().replicate(N, 1);
  for (int j = 1; j < n; ++j)
    for (int i = 0; i < j; ++i) qp.H(i, j) = qp.H(j, i);
  // The step targets (MpcProblem::stepTarget) move with the references' velocities and yaw
  // and with d: the roll and pitch targets of state k + 1 through Hr's roll and pitch
  // columns of block k (dh/dR = Hr), the thrust target of input k through RR. Added after
  // every block of Hr is written, since a_1 reads the velocity of step 2.
  for (int k = 0; k < N; ++k) {
    const int c = kNu * (k + 1);
    StepTargetJacobian jac;
    const StepTarget t = p.stepTarget(refs, k + 1, d, &jac);
    const auto hr_k = qp.Hr.block(0, kNx * k, c, kNx);
    const double r_thrust = p.rDiag()[0];
    // j3 (3 x cols): derivative of (roll, pitch, thrust) by the entries of `cols`.
    auto add = [&](auto cols, const auto& j3) {
      cols.topRows(c).noalias() += hr_k.col(kRoll) * j3.row(0) + hr_k.col(kPitch) * j3.row(1);
      cols.row(kNu * k) -= r_thrust * j3.row(2);
    };
    if (jac.hi > jac.lo) {
      add(qp.Hr.middleCols<3>(kNx * (jac.hi - 1) + kVx), jac.dv);
      add(qp.Hr.middleCols<3>(kNx * (jac.lo - 1) + kVx), (-jac.dv).eval());
    }
    add(qp.Hr.middleCols<3>(kNx * k + kVx), jac.dv_own);
    add(qp.Hr.col(kNx * k + kYaw), jac.dyaw);
    add(qp.Hd.leftCols<kNd>(), jac.dd);
    // Input cost about u_t = (thrust target, -tau_d): RR (U* - U_t) in h0, +R on the torque
    // columns of Hd (d u_t / d tau_d = -I).
    Vector4 u_target;
    u_target << t.thrust, -d.tail<3>();
    qp.h0.segment<kNu>(kNu * k) += p.rDiag().cwiseProduct(U.segment<kNu>(kNu * k) - u_target);
    for (int i = 0; i < 3; ++i) qp.Hd(kNu * k + 1 + i, 3 + i) += p.rDiag()[1 + i];
  }

  // State rows: sign * (x*[k+1] + AA_k xbar0 + BB_k Ubar)[index] <= bound.
  for (int k = 0; k < N; ++k) {
    for (int i = 0; i < per; ++i) {
      const StateRow& row = p.stateRows()[i];
      const int r = k * per + i, sr = kNx * k + row.index;
      qp.Gamma.row(r) = row.sign * qp.BB.row(sr);
      qp.gamma0[r] = row.bound - row.sign * qp.nominal.x[k + 1][row.index];
      qp.Gx0.row(r) = -row.sign * qp.AA.row(sr);
      qp.Gd0.row(r) = -row.sign * qp.DD.row(sr);
    }
  }
  qp.Gamma.middleRows(ns, n).setIdentity();
  qp.Gamma.middleRows(ns + n, n) = -Eigen::MatrixXd::Identity(n, n);
  qp.gamma0.segment(ns, n) = p.UMax() - U;
  qp.gamma0.segment(ns + n, n) = U - p.UMin();
  qp.Gx0.bottomRows(2 * n).setZero();
  qp.Gd0.bottomRows(2 * n).setZero();
}

ElasticQp::ElasticQp(const MpcProblem& problem)
    : problem_(problem),
      solver_(problem.numInputs(), 2 * problem.numInputs(), problem.settings().qp) {}

bool ElasticQp::solve(const LocalQp& q, const Eigen::VectorXd& h, const Eigen::VectorXd& gamma) {
  // Variables [Ubar ; c_S]; rows: the state rows (less c where soft), -c <= 0, the input rows.
  const NlpSettings& s = problem_.settings().nlp;
  const int n = problem_.numInputs(), ns = problem_.numStateRows(), m = q.numRows();
  slot_.assign(ns, -1);
  soft_.clear();
  for (int i = 0; i < ns; ++i)
    if (gamma[i] < 0.0) slot_[i] = static_cast<int>(soft_.size()), soft_.push_back(i);
  for (int round = 0; round <= ns; ++round) {
    const int nc = static_cast<int>(soft_.size()), nz = n + nc, rows = m + nc;
    H_.setZero(nz, nz);
    H_.topLeftCorner(n, n) = q.H;
    H_.diagonal().tail(nc).setConstant(s.elastic_quadratic);
    h_.resize(nz);
    h_.head(n) = h;
    h_.tail(nc).setConstant(s.elastic_linear);
    G_.setZero(rows, nz);
    g_.setZero(rows);
    G_.topLeftCorner(ns, n) = q.Gamma.topRows(ns);
    g_.head(ns) = gamma.head(ns);
    for (int c = 0; c < nc; ++c) {
      G_(soft_[c], n + c) = -1.0;
      G_(ns + c, n + c) = -1.0;
    }
    G_.bottomLeftCorner(m - ns, n) = q.Gamma.bottomRows(m - ns);
    g_.tail(m - ns) = gamma.tail(m - ns);
    if (solver_.numVariables() != nz || solver_.maxRows() < rows) solver_.resize(nz, rows);
    const QpStatus st = solver_.solve(H_, h_, G_, g_);
    if (st == QpStatus::kInfeasible && nc < ns) {
      // Hard rows that cannot hold with the others: every state row soft.
      for (int i = 0; i < ns; ++i)
        if (slot_[i] < 0) slot_[i] = static_cast<int>(soft_.size()), soft_.push_back(i);
      continue;
    }
    if (st != QpStatus::kOptimal) return false;
    const auto lam = solver_.multipliers();
    bool grown = false;
    for (int i = 0; i < ns; ++i)
      if (slot_[i] < 0 && lam[i] > s.elastic_linear) {
        slot_[i] = static_cast<int>(soft_.size());
        soft_.push_back(i);
        grown = true;
      }
    if (grown) continue;
    // At Ubar = 0 the least slacks are c = max(0, -gamma) (0 on the hard rows).
    predicted_ = solver_.info().objective - problem_.elasticPenalty(-gamma.head(ns));
    step_ = solver_.solution().head(n);
    return step_.allFinite();
  }
  return false;
}

void ElasticQp::sets(double tol, std::vector<int>& active, std::vector<int>& elastic) const {
  const int n = problem_.numInputs(), ns = problem_.numStateRows();
  const int nc = static_cast<int>(soft_.size());
  const Eigen::VectorXd& z = solver_.solution();
  auto slack = [&](int i) { return slot_[i] < 0 ? 0.0 : z[n + slot_[i]]; };
  active.clear();
  elastic.clear();
  for (int r : solver_.activeSet()) {
    if (r < ns) {
      if (slack(r) <= tol) active.push_back(r);
    } else if (r >= ns + nc) {
      active.push_back(r - nc);  // an input row
    }
  }
  for (int i = 0; i < ns; ++i)
    if (slack(i) > tol) elastic.push_back(i);
}

}  // namespace npe

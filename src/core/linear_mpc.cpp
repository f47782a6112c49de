#include "npe_control/core/linear_mpc.h"

#include "npe_control/core/condensing.h"
#include "npe_control/core/timing.h"

#include <Eigen/Cholesky>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace npe {
namespace {

int checkedHorizon(int horizon) {
  if (horizon < 1)
    throw std::invalid_argument("LinearMpc: horizon must be >= 1, got " + std::to_string(horizon));
  return horizon;
}

}  // namespace

LinearMpc::LinearMpc(const NpeSettings& settings, int horizon)
    : problem_(settings, checkedHorizon(horizon)),
      horizon_(horizon),
      nu_(kNu * horizon),
      nc_(problem_.numStateRows()),
      nz_(nu_ + nc_),
      m_(2 * nc_ + 2 * nu_),
      rho_(settings.intermediate.slack_linear),
      u_min_(problem_.uMin()),
      u_max_(problem_.uMax()),
      u_hover_(problem_.uHover()),
      slots_small_(std::min(nc_, 2 * horizon)),
      small_(nu_ + slots_small_, 2 * nu_ + 2 * slots_small_, settings.qp),
      full_(nz_, m_, settings.qp) {
  // The Hessian is built once in the yaw-0 frame; that is only the problem at every yaw if
  // the cost cannot tell the rotated frame from the world frame.
  const Vector12 q = settings.weights.q;
  if (q[kPx] != q[kPy] || q[kVx] != q[kVy])
    throw std::invalid_argument(
        "LinearMpc: weights.q must have equal x and y entries for position and velocity (the "
        "hover linearisation at the current yaw is built by rotating into a yaw-0 frame)");
  if (!(settings.intermediate.slack_quadratic > 0.0) || !(rho_ >= 0.0))
    throw std::invalid_argument(
        "LinearMpc: intermediate.slack_quadratic must be > 0 and "
        "intermediate.slack_linear >= 0");

  // Hover is an equilibrium, so the affine term of the linearisation vanishes.
  const QuadrotorModel& model = problem_.model();
  Vector12 x_next;
  Matrix12 A;
  Matrix12x4 B;
  model.stepJacobians(Vector12::Zero(), u_hover_, x_next, A, B);
  Trajectory traj(horizon_);
  for (int k = 0; k < horizon_; ++k) {
    traj.x[k].setZero();
    traj.A[k] = A;
    traj.B[k] = B;
  }
  traj.x[horizon_].setZero();
  AA_.resize(kNx * horizon_, kNx);
  BB_.resize(kNx * horizon_, nu_);
  condense(traj, AA_, BB_);
  DD_.resize(kNx * horizon_, kNd);
  condenseDisturbance(model, traj, DD_);

  // M = BB' QQ, Huu = BB' QQ BB + RR.
  M_.resize(nu_, kNx * horizon_);
  for (int k = 0; k < horizon_; ++k)
    M_.middleCols(kNx * k, kNx).noalias() =
        BB_.middleRows(kNx * k, kNx).transpose() * problem_.weight(k + 1);
  Eigen::MatrixXd Huu = M_ * BB_;
  for (int k = 0; k < horizon_; ++k) Huu.diagonal().segment<kNu>(kNu * k) += problem_.rDiag();
  Huu = 0.5 * (Huu + Huu.transpose());  // exact symmetry for the Cholesky
  const Eigen::LLT<Eigen::MatrixXd> llt(Huu);
  if (llt.info() != Eigen::Success)
    throw std::runtime_error("LinearMpc: input Hessian is not positive definite");
  Hinv0_ = llt.solve(Eigen::MatrixXd::Identity(nu_, nu_)).topRows(kNu);

  H_ = Eigen::MatrixXd::Zero(nz_, nz_);
  H_.topLeftCorner(nu_, nu_) = Huu;
  H_.bottomRightCorner(nc_, nc_).diagonal().setConstant(settings.intermediate.slack_quadratic);

  h_ = Eigen::VectorXd::Zero(nz_);
  h_.tail(nc_).setConstant(rho_);

  G_ = Eigen::MatrixXd::Zero(m_, nz_);
  g_ = Eigen::VectorXd::Zero(m_);
  const std::vector<StateRow>& rows = problem_.stateRows();
  const int per = problem_.rowsPerStep();
  for (int k = 0; k < horizon_; ++k)
    for (int i = 0; i < per; ++i) {
      const int r = k * per + i;
      // Horizontal velocity rows are rewritten every tick (buildRotatingRows).
      G_.row(r).head(nu_) = rows[i].sign * BB_.row(kNx * k + rows[i].index);
      G_(r, nu_ + r) = -1.0;
    }
  G_.block(nc_, nu_, nc_, nc_).diagonal().setConstant(-1.0);
  G_.block(2 * nc_, 0, nu_, nu_).diagonal().setConstant(1.0);
  G_.block(2 * nc_ + nu_, 0, nu_, nu_).diagonal().setConstant(-1.0);
  g_.segment(2 * nc_, nu_) = problem_.UMax() - problem_.UHover();
  g_.segment(2 * nc_ + nu_, nu_) = problem_.UHover() - problem_.UMin();

  // Both solvers see [Ubar ; slack slots]; H restricted to the first slots is still
  // blockdiag(Huu, P I), so each is factorised once.
  const int ns = nu_ + slots_small_;
  if (!full_.factorize(H_) || !small_.factorize(H_.topLeftCorner(ns, ns)))
    throw std::runtime_error("LinearMpc: QpSolver::factorize failed");

  xbar0_ = Vector12::Zero();
  rbar_ = Eigen::VectorXd::Zero(kNx * horizon_);
  u_target_ = Eigen::VectorXd::Zero(kNu * horizon_);
  xfree_ = Eigen::VectorXd::Zero(kNx * horizon_);
  err_ = Eigen::VectorXd::Zero(kNx * horizon_);
  Gsub_ = Eigen::MatrixXd::Zero(m_, nz_);
  gsub_ = Eigen::VectorXd::Zero(m_);
  Gsub_.topRows(2 * nu_) = G_.bottomRows(2 * nu_);
  gsub_.head(2 * nu_) = g_.tail(2 * nu_);
  hsub_ = h_;
  slot_of_.assign(nc_, -1);
  sub_to_full_.assign(m_, -1);
  for (int j = 0; j < 2 * nu_; ++j) sub_to_full_[j] = 2 * nc_ + j;
  full_to_sub_.assign(m_, -1);
  for (int j = 0; j < 2 * nu_; ++j) full_to_sub_[2 * nc_ + j] = j;
  in_soft_.assign(nc_, 0);
  warm_full_.reserve(m_ + nz_);
  warm_sub_.reserve(m_ + nz_);
  z_ = Eigen::VectorXd::Zero(nz_);
  lambda_ = Eigen::VectorXd::Zero(m_);
  reset();
}

void LinearMpc::reset() {
  clearWarmStart();
  have_solution_ = false;
}

void LinearMpc::buildRotatingRows(double c, double s) {
  // World velocity = Rz(yaw0) * rotated-frame velocity; the bounds are on world axes.
  const std::vector<StateRow>& rows = problem_.stateRows();
  const int per = problem_.rowsPerStep();
  for (int k = 0; k < horizon_; ++k) {
    const int cols = kNu * (k + 1);  // BB is block lower triangular
    const auto bx = BB_.row(kNx * k + kVx).head(cols);
    const auto by = BB_.row(kNx * k + kVy).head(cols);
    for (int i = 0; i < per; ++i) {
      const int r = k * per + i;
      if (rows[i].index == kVx)
        G_.row(r).head(cols) = rows[i].sign * (c * bx - s * by);
      else if (rows[i].index == kVy)
        G_.row(r).head(cols) = rows[i].sign * (s * bx + c * by);
    }
  }
}

bool LinearMpc::compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                        Vector4& u, const Vector6& d) {
  const auto start = std::chrono::steady_clock::now();
  info_ = LinearMpcInfo();
  const int nr = kNx * horizon_;
  if (refs.size() < nr || !x0.allFinite() || !refs.head(nr).allFinite() || !d.allFinite()) {
    h_.head(nu_).setZero();
    fallback(u, false);
    reset();
    info_.solve_time_ms = elapsedMs(start);
    return false;
  }

  p0_ = x0.segment<3>(kPx);
  yaw0_ = x0[kYaw];
  cos0_ = std::cos(yaw0_);
  sin0_ = std::sin(yaw0_);
  const double c = cos0_, s = sin0_;
  // Express a world vector in the frame yawed by yaw0: Rz(yaw0)' v.
  auto rotIn = [c, s](double vx, double vy, double& ox, double& oy) {
    ox = c * vx + s * vy;
    oy = -s * vx + c * vy;
  };

  xbar0_.setZero();  // position and yaw deviations from the linearisation point are 0
  rotIn(x0[kVx], x0[kVy], xbar0_[kVx], xbar0_[kVy]);
  xbar0_[kVz] = x0[kVz];
  xbar0_[kRoll] = x0[kRoll];
  xbar0_[kPitch] = x0[kPitch];
  xbar0_.segment<3>(kWx) = x0.segment<3>(kWx);

  // The disturbance in the same frame: the world force rotated in, the body torque as it is
  // (at hover the body frame is the yawed frame).
  Vector6 dbar = d;
  rotIn(d[0], d[1], dbar[0], dbar[1]);
  for (int k = 0; k < horizon_; ++k) {
    const auto r = refs.segment<kNx>(kNx * k);
    auto rb = rbar_.segment<kNx>(kNx * k);
    rotIn(r[kPx] - p0_[0], r[kPy] - p0_[1], rb[kPx], rb[kPy]);
    rb[kPz] = r[kPz] - p0_[2];
    rotIn(r[kVx], r[kVy], rb[kVx], rb[kVy]);
    rb[kVz] = r[kVz];
    // The step target's tilt (MpcProblem::stepTarget): roll and pitch are taken about the
    // reference's yaw, so they are the same in the frame yawed by yaw0. Its lift (the
    // vertical force) is the thrust target, the linear model's vertical force: with
    // thrust_tilt_compensation the plant's vertical force is then the predicted one.
    const StepTarget t = problem_.stepTarget(refs, k + 1, d);
    rb[kRoll] = r[kRoll] + t.roll;
    rb[kPitch] = r[kPitch] + t.pitch;
    u_target_.segment<kNu>(kNu * k) << t.lift - u_hover_[0], -d.tail<3>();
    rb[kYaw] = wrapAngle(r[kYaw] - yaw0_);
    rb.segment<3>(kWx) = r.segment<3>(kWx);
  }

  xfree_.noalias() = AA_ * xbar0_;
  // At hover the linear model turns a tilt into m g times it of horizontal force, the
  // vehicle under d into T = m g - f_z times it (MpcProblem::stepTarget): the horizontal
  // force is scaled by m g / T so that the linear model's equilibrium tilt is the plant's.
  const double weight = problem_.model().mass() * problem_.model().gravity();
  Vector6 d_lin = dbar;
  d_lin.head<2>() *= weight / std::max(weight - d[2], 0.1 * weight);
  xfree_.noalias() += DD_ * d_lin;
  err_ = xfree_ - rbar_;
  h_.head(nu_).noalias() = M_ * err_;
  // Input cost about the step targets: 1/2 (ubar - ubar_t)' R (ubar - ubar_t).
  h_.head(nu_) -= problem_.rDiag().replicate(horizon_, 1).cwiseProduct(u_target_);

  const std::vector<StateRow>& rows = problem_.stateRows();
  const int per = problem_.rowsPerStep();
  for (int k = 0; k < horizon_; ++k) {
    const auto xf = xfree_.segment<kNx>(kNx * k);
    for (int i = 0; i < per; ++i) {
      double value;
      if (rows[i].index == kVx)
        value = c * xf[kVx] - s * xf[kVy];
      else if (rows[i].index == kVy)
        value = s * xf[kVx] + c * xf[kVy];
      else
        value = xf[rows[i].index];
      g_[k * per + i] = rows[i].bound - rows[i].sign * value;
    }
  }
  buildRotatingRows(c, s);

  if (!warm_start_enabled_) clearWarmStart();
  info_.warm_started = warm_start_enabled_ && have_solution_;

  // Row screening (exact): a state row whose slack is zero at the optimum and which is
  // satisfied contributes nothing, so only the rows in the soft set S get their pair
  // (Gs_i U - c_i <= gs_i, -c_i <= 0); the slack of a row outside S appears in no row and is
  // discarded. If the solution satisfies every row outside S, c_i = 0 with multipliers
  // (0, rho) completes it to the optimum of the full QP (see reconstruct). Otherwise the
  // violated rows join S and the QP is re-solved warm. This keeps the dual method from
  // adding 10H slack-bound rows every tick, which dominated the solve time.
  QpStatus status = QpStatus::kInvalidInput;
  hsub_.head(nu_) = h_.head(nu_);
  for (int round = 0; round <= nc_; ++round) {
    const int ms = buildSubproblem();
    const int n = solver_->numVariables();
    status = solver_->solveFactorized(hsub_.head(n), Gsub_.topLeftCorner(ms, n), gsub_.head(ms),
                                      warm_start_enabled_ ? &warm_sub_ : nullptr);
    ++info_.rounds;
    info_.iterations += solver_->info().iterations;
    if (status != QpStatus::kOptimal) break;
    const Eigen::Ref<const Eigen::VectorXd> U = solver_->solution().head(nu_);
    bool added = false;
    for (int i = 0; i < nc_; ++i) {
      if (in_soft_[i]) continue;
      if (G_.row(i).head(nu_).dot(U) - g_[i] > 0.0) {
        in_soft_[i] = 1;
        added = true;
      }
    }
    // Carry the active set over in full-row numbering (the next subproblem renumbers).
    warm_full_.clear();
    for (int j : solver_->activeSet()) warm_full_.push_back(sub_to_full_[j]);
    if (!added) break;
  }
  info_.status = status;

  if (status != QpStatus::kOptimal || !solver_->solution().allFinite()) {
    fallback(u, true);
    reset();
    info_.solve_time_ms = elapsedMs(start);
    return false;
  }
  reconstruct();
  // The solver's primal tolerance (~1e-9) may leave u a hair outside its box.
  u = u_hover_ + z_.head<kNu>();
  // The QP's thrust is the vertical force of its model about hover; the plant's vertical
  // force is the thrust times cos(roll) cos(pitch) (held >= 0.5: past 60 degrees of tilt the
  // compensation would ask for more than it can mean).
  if (problem_.settings().intermediate.thrust_tilt_compensation)
    u[0] /= std::max(0.5, std::cos(x0[kRoll]) * std::cos(x0[kPitch]));
  u = u.cwiseMax(u_min_).cwiseMin(u_max_);
  // Next tick's soft set: the rows whose bound is binding or violated now.
  for (int i = 0; i < nc_; ++i) in_soft_[i] = 0;
  for (int r : warm_full_)
    if (r < nc_) in_soft_[r] = 1;
  have_solution_ = true;
  info_.solve_time_ms = elapsedMs(start);
  return true;
}

int LinearMpc::buildSubproblem() {
  // The slacks of S get consecutive slots after Ubar; with few soft rows the small solver
  // (2H slots) is used, since the solver's cost grows with the square of its variables.
  int count = 0;
  for (int i = 0; i < nc_; ++i) slot_of_[i] = in_soft_[i] ? count++ : -1;
  solver_ = count <= slots_small_ ? &small_ : &full_;
  const int n = solver_->numVariables();
  // Input rows sit at the top of Gsub_ permanently (copied in the constructor).
  int ms = 2 * nu_;
  std::fill(full_to_sub_.begin(), full_to_sub_.begin() + 2 * nc_, -1);
  for (int pass = 0; pass < 2; ++pass)
    for (int i = 0; i < nc_; ++i) {
      if (slot_of_[i] < 0) continue;
      const int full = pass * nc_ + i;  // state row i, then its slack bound -c_i <= 0
      auto row = Gsub_.row(ms).head(n);
      row.setZero();
      if (pass == 0) row.head(nu_) = G_.row(i).head(nu_);
      row[nu_ + slot_of_[i]] = -1.0;
      gsub_[ms] = g_[full];
      sub_to_full_[ms] = full;
      full_to_sub_[full] = ms;
      ++ms;
    }
  warm_sub_.clear();
  for (int r : warm_full_) {
    const int j = full_to_sub_[r];
    if (j >= 0) warm_sub_.push_back(j);
  }
  info_.soft_rows = count;
  return ms;
}

void LinearMpc::reconstruct() {
  const Eigen::VectorXd& zs = solver_->solution();
  const Eigen::Ref<const Eigen::VectorXd> lam = solver_->multipliers();
  z_.head(nu_) = zs.head(nu_);
  lambda_.setZero();
  int active = 0;
  for (int j = 0; j < lam.size(); ++j) {
    lambda_[sub_to_full_[j]] = lam[j];
  }
  active += static_cast<int>(solver_->activeSet().size());
  double slack_max = 0.0;
  for (int i = 0; i < nc_; ++i) {
    if (slot_of_[i] >= 0) {
      z_[nu_ + i] = zs[nu_ + slot_of_[i]];
      slack_max = std::max(slack_max, z_[nu_ + i]);
    } else {
      // Stationarity in c_i at c_i = 0 with the state row inactive: P 0 + rho - mu_i = 0.
      z_[nu_ + i] = 0.0;
      lambda_[nc_ + i] = rho_;
      ++active;
    }
  }
  info_.active_rows = active;
  info_.slack_max = slack_max;
}

void LinearMpc::clearWarmStart() {
  warm_full_.clear();
  warm_sub_.clear();
  std::fill(in_soft_.begin(), in_soft_.end(), 0);
}

void LinearMpc::fallback(Vector4& u, bool input_finite) {
  info_.fallback = true;
  if (input_finite) {
    // The unconstrained MPC (H is block diagonal in Ubar and c), clamped to the input box.
    Vector4 ubar0;
    ubar0.noalias() = -Hinv0_ * h_.head(nu_);
    if (ubar0.allFinite()) {
      u = (u_hover_ + ubar0).cwiseMax(u_min_).cwiseMin(u_max_);
      return;
    }
  }
  u = u_hover_.cwiseMax(u_min_).cwiseMin(u_max_);
  u.tail<3>().setZero();
}

void LinearMpc::plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const {
  const int n = static_cast<int>(U.size()) / kNu;
  for (int k = 0; k < n; ++k) {
    const int j = std::min(k, horizon_ - 1);
    U.segment<kNu>(kNu * k) =
        info_.fallback || !have_solution_ ? u_hover_ : Vector4(u_hover_ + z_.segment<kNu>(kNu * j));
  }
}

void LinearMpc::predictedStates(Eigen::Ref<Eigen::VectorXd> X) const {
  const int nr = kNx * horizon_;
  if (X.size() != nr) return;
  if (!have_solution_) {
    X.setConstant(std::numeric_limits<double>::quiet_NaN());
    return;
  }
  X.noalias() = BB_ * z_.head(nu_);
  X += xfree_;
  const double c = cos0_, s = sin0_;
  for (int k = 0; k < horizon_; ++k) {
    auto x = X.segment<kNx>(kNx * k);
    const double px = x[kPx], py = x[kPy], vx = x[kVx], vy = x[kVy];
    x[kPx] = p0_[0] + c * px - s * py;
    x[kPy] = p0_[1] + s * px + c * py;
    x[kPz] += p0_[2];
    x[kVx] = c * vx - s * vy;
    x[kVy] = s * vx + c * vy;
    x[kYaw] = wrapAngle(x[kYaw] + yaw0_);
  }
}

}  // namespace npe

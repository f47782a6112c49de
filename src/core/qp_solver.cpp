// Goldfarb-Idnani dual active-set method, see qp_solver.h. Internally rows are written in
// the ">=" form of the paper: n_i' z >= b_i with n_i = -G_i', b_i = -g_i, so that the
// slack s_i = g_i - G_i z is >= 0 when row i holds and the multipliers u >= 0 satisfy
// H z + h = N u, i.e. H z + h + G_A' lambda = 0 with lambda = u.
#include "npe_control/core/qp_solver.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace npe {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// A candidate row whose normal has a component orthogonal (in the H^-1 metric) to the
// active normals below this fraction of its length is treated as linearly dependent: the
// full step would be ~1/kDependent^2 long and meaningless.
constexpr double kDependent = 1e-10;
// Cholesky pivots below this fraction of the largest diagonal entry mean "not SPD".
constexpr double kPivot = 1e-14;

// Lower Cholesky factor of H (lower triangle read) into L, left-looking: column j is
// H(j:, j) - L(j:, :j) L(j, :j)', one gemv on a contiguous copy of row j (in w) so that
// Eigen's register-blocked kernel does the work. 0: ok, 1: not positive definite, 2:
// non-finite.
int choleskyLower(const Eigen::Ref<const Eigen::MatrixXd>& H, Eigen::MatrixXd& L,
                  Eigen::VectorXd& w) {
  const int n = static_cast<int>(L.rows());
  double max_diag = 0.0;
  for (int j = 0; j < n; ++j) max_diag = std::max(max_diag, std::abs(H(j, j)));
  const double pivot_min = kPivot * max_diag;
  for (int j = 0; j < n; ++j) {
    const int len = n - j;
    auto col = L.col(j).tail(len);
    col = H.col(j).tail(len);
    if (j > 0) {
      w.head(j) = L.row(j).head(j).transpose();
      col.noalias() -= L.block(j, 0, len, j) * w.head(j);
    }
    const double ajj = col[0];
    if (!std::isfinite(ajj)) return 2;
    if (!(ajj > pivot_min)) return 1;
    const double ljj = std::sqrt(ajj);
    col[0] = ljj;
    col.tail(len - 1) *= 1.0 / ljj;
  }
  return 0;
}

// J = L^-T (upper triangular): L' J = I gives column i of J as
// -(J(:i, :i) L(i, :i)') / L(i, i) above the diagonal, a triangular gemv on the columns
// already done; 1 / L(i, i) on it; 0 below.
void invertTransposed(const Eigen::MatrixXd& L, Eigen::MatrixXd& J, Eigen::VectorXd& w) {
  const int n = static_cast<int>(L.rows());
  for (int i = 0; i < n; ++i) {
    const double inv = 1.0 / L(i, i);
    if (i > 0) {
      w.head(i) = L.row(i).head(i).transpose();
      J.col(i).head(i).noalias() = J.topLeftCorner(i, i).triangularView<Eigen::Upper>() * w.head(i);
      J.col(i).head(i) *= -inv;
    }
    J(i, i) = inv;
    J.col(i).tail(n - i - 1).setZero();
  }
}

// z = -H^-1 h with H = L L'.
void unconstrainedMinimiser(const Eigen::MatrixXd& L, const Eigen::Ref<const Eigen::VectorXd>& h,
                            Eigen::VectorXd& z) {
  z = -h;
  L.triangularView<Eigen::Lower>().solveInPlace(z);
  L.triangularView<Eigen::Lower>().transpose().solveInPlace(z);
}

bool allFinite(const Eigen::Ref<const Eigen::MatrixXd>& M) {
  // Sum of x*0 is 0 for finite data and NaN as soon as one entry is NaN or infinite; one
  // pass without branches.
  for (Eigen::Index j = 0; j < M.cols(); ++j) {
    if (!std::isfinite((M.col(j) * 0.0).sum())) return false;
  }
  return true;
}

}  // namespace

const char* toString(QpStatus status) {
  switch (status) {
    case QpStatus::kOptimal:
      return "optimal";
    case QpStatus::kInfeasible:
      return "infeasible";
    case QpStatus::kMaxIterations:
      return "max_iterations";
    case QpStatus::kNotConvex:
      return "not_convex";
    case QpStatus::kNumericalError:
      return "numerical_error";
    case QpStatus::kInvalidInput:
      return "invalid_input";
  }
  return "unknown";
}

QpSolver::QpSolver(int n, int m, const QpSettings& settings) : settings_(settings) { resize(n, m); }

void QpSolver::resize(int n, int m) {
  n_ = std::max(n, 0);
  m_max_ = std::max(m, 0);
  m_used_ = 0;
  z_.setZero(n_);
  lambda_.setZero(m_max_);
  active_.clear();
  active_.reserve(n_ + 1);
  L_.setZero(n_, n_);
  Lf_.setZero(n_, n_);
  Hf_.setZero(n_, n_);
  J0f_.setZero(n_, n_);
  J_.setZero(n_, n_);
  R_.setZero(n_, n_ + 1);
  d_.setZero(n_);
  zstep_.setZero(n_);
  rstep_.setZero(n_ + 1);
  u_.setZero(n_ + 1);
  np_.setZero(n_);
  w_.setZero(n_);
  v_.setZero(n_);
  s_.setZero(m_max_);
  rownorm_.setZero(m_max_);
  act_idx_.assign(n_ + 1, 0);
  is_active_.assign(m_max_, 0);
  info_ = QpInfo();
  j_ready_ = false;
  factorized_ = false;
}

bool QpSolver::checkSizes(const Eigen::Ref<const Eigen::VectorXd>& h,
                          const Eigen::Ref<const Eigen::MatrixXd>& G,
                          const Eigen::Ref<const Eigen::VectorXd>& g) const {
  return n_ > 0 && h.size() == n_ && G.cols() == n_ && G.rows() <= m_max_ && g.size() == G.rows();
}

bool QpSolver::factorize(const Eigen::Ref<const Eigen::MatrixXd>& H) {
  factorized_ = false;
  if (n_ <= 0 || H.rows() != n_ || H.cols() != n_ || !allFinite(H)) return false;
  if (choleskyLower(H, Lf_, w_) != 0) return false;
  invertTransposed(Lf_, J0f_, w_);
  Hf_ = H;
  factorized_ = true;
  return true;
}

QpStatus QpSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& H,
                         const Eigen::Ref<const Eigen::VectorXd>& h,
                         const Eigen::Ref<const Eigen::MatrixXd>& G,
                         const Eigen::Ref<const Eigen::VectorXd>& g,
                         const std::vector<int>* warm_start) {
  const auto t0 = std::chrono::steady_clock::now();
  QpStatus status;
  ran_ = false;
  if (!checkSizes(h, G, g) || H.rows() != n_ || H.cols() != n_) {
    status = QpStatus::kInvalidInput;
  } else if (!allFinite(H) || !allFinite(h)) {
    status = QpStatus::kNumericalError;
  } else {
    const int chol = choleskyLower(H, L_, w_);
    if (chol == 0) {
      status = run(H, L_, JSource::kFromL, h, G, g, warm_start);
    } else {
      status = chol == 1 ? QpStatus::kNotConvex : QpStatus::kNumericalError;
    }
  }
  if (!ran_) reportEarlyExit(status, G.rows());
  info_.solve_time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  return status;
}

QpStatus QpSolver::solveFactorized(const Eigen::Ref<const Eigen::VectorXd>& h,
                                   const Eigen::Ref<const Eigen::MatrixXd>& G,
                                   const Eigen::Ref<const Eigen::VectorXd>& g,
                                   const std::vector<int>* warm_start) {
  const auto t0 = std::chrono::steady_clock::now();
  QpStatus status;
  ran_ = false;
  if (!factorized_ || !checkSizes(h, G, g)) {
    status = QpStatus::kInvalidInput;
  } else if (!allFinite(h)) {
    status = QpStatus::kNumericalError;
  } else {
    status = run(Hf_, Lf_, JSource::kFromFactorized, h, G, g, warm_start);
  }
  if (!ran_) reportEarlyExit(status, G.rows());
  info_.solve_time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  return status;
}

// Nothing was iterated: a clean report rather than the previous solve's.
void QpSolver::reportEarlyExit(QpStatus status, Eigen::Index rows) {
  info_ = QpInfo();
  info_.status = status;
  m_used_ = rows <= m_max_ ? static_cast<int>(rows) : 0;
  lambda_.head(m_used_).setZero();
  active_.clear();
  z_.setZero();
}

void QpSolver::ensureJ(const Eigen::MatrixXd& L, JSource jsrc) {
  if (j_ready_) return;
  if (jsrc == JSource::kFromL) {
    invertTransposed(L, J_, w_);
  } else {
    J_ = J0f_;
  }
  j_ready_ = true;
}

double QpSolver::rowNorm(const Eigen::Ref<const Eigen::MatrixXd>& G, int i) {
  double r = rownorm_[i];
  if (r < 0.0) {
    r = G.row(i).norm();
    rownorm_[i] = r;
  }
  return r;
}

// d_ = J' n_p and zstep_ = J2 d2 are current. One Householder reflection P on the
// trailing columns J2 = J(:, q:) maps d2 to alpha e_0, so that J' n_p = [d1; alpha; 0] and
// R gains the column [d1; alpha]. J2 P = J2 - beta (J2 v) v' with J2 v = J2 d2 - alpha J2 e0
// = zstep - alpha J(:, q): the primal step already paid for most of it.
void QpSolver::addConstraint(int q, double d2_norm) {
  const int p = n_ - q;
  const double x0 = d_[q];
  const double alpha = x0 >= 0.0 ? -d2_norm : d2_norm;
  if (p > 1) {
    const double v0 = x0 - alpha;
    const double beta = 1.0 / (d2_norm * (d2_norm + std::abs(x0)));
    w_.noalias() = zstep_ - alpha * J_.col(q);
    w_ *= beta;
    double* jp = J_.data() + static_cast<std::ptrdiff_t>(q) * n_;
    const double* __restrict wp = w_.data();
    for (int j = 0; j < p; ++j) {
      const double vj = j == 0 ? v0 : d_[q + j];
      if (vj == 0.0) continue;
      double* __restrict cj = jp + static_cast<std::ptrdiff_t>(j) * n_;
      for (int i = 0; i < n_; ++i) cj[i] -= vj * wp[i];
    }
    R_.col(q).head(q) = d_.head(q);
    R_(q, q) = alpha;
  } else {
    R_.col(q).head(q) = d_.head(q);
    R_(q, q) = x0;
  }
}

// Remove active entry k (0 <= k < q) and the candidate slot shifts with it: act_idx_ and
// u_ hold q + 1 entries (the last one is the row being added). R becomes upper Hessenberg
// from column k on; Givens rotations on rows (j, j+1) of R and columns (j, j+1) of J
// restore the triangle.
void QpSolver::dropConstraint(int& q, int k) {
  is_active_[act_idx_[k]] = 0;
  for (int i = k; i < q; ++i) {
    act_idx_[i] = act_idx_[i + 1];
    u_[i] = u_[i + 1];
  }
  for (int i = k; i < q - 1; ++i) R_.col(i).head(i + 2) = R_.col(i + 1).head(i + 2);
  --q;
  double* jd = J_.data();
  for (int j = k; j < q; ++j) {
    double cc = R_(j, j);
    double ss = R_(j + 1, j);
    const double hyp = std::hypot(cc, ss);
    if (hyp == 0.0) continue;
    cc /= hyp;
    ss /= hyp;
    R_(j + 1, j) = 0.0;
    if (cc < 0.0) {
      R_(j, j) = -hyp;
      cc = -cc;
      ss = -ss;
    } else {
      R_(j, j) = hyp;
    }
    for (int c = j + 1; c < q; ++c) {
      const double t1 = R_(j, c);
      const double t2 = R_(j + 1, c);
      R_(j, c) = cc * t1 + ss * t2;
      R_(j + 1, c) = ss * t1 - cc * t2;
    }
    double* __restrict a = jd + static_cast<std::ptrdiff_t>(j) * n_;
    double* __restrict b = a + n_;
    for (int i = 0; i < n_; ++i) {
      const double t1 = a[i];
      const double t2 = b[i];
      a[i] = cc * t1 + ss * t2;
      b[i] = ss * t1 - cc * t2;
    }
  }
}

// Minimiser of the objective on {G_A z = g_A} and its multipliers from the factorisation:
// with c = R^-T b (b = -g_A) and w = J' h: z = J1 c - J2 w2, u = R^-1 (c + w1).
void QpSolver::computeKktPoint(int q, const Eigen::Ref<const Eigen::VectorXd>& h,
                               const Eigen::Ref<const Eigen::VectorXd>& g) {
  d_.noalias() = J_.transpose() * h;  // w, kept in d_
  for (int k = 0; k < q; ++k) rstep_[k] = -g[act_idx_[k]];
  if (q > 0) {
    R_.topLeftCorner(q, q).triangularView<Eigen::Upper>().transpose().solveInPlace(rstep_.head(q));
  }
  z_.noalias() = -J_.rightCols(n_ - q) * d_.tail(n_ - q);
  if (q > 0) {
    z_.noalias() += J_.leftCols(q) * rstep_.head(q);
    u_.head(q) = rstep_.head(q) + d_.head(q);
    R_.topLeftCorner(q, q).triangularView<Eigen::Upper>().solveInPlace(u_.head(q));
  }
}

QpStatus QpSolver::run(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::MatrixXd& L,
                       JSource jsrc, const Eigen::Ref<const Eigen::VectorXd>& h,
                       const Eigen::Ref<const Eigen::MatrixXd>& G,
                       const Eigen::Ref<const Eigen::VectorXd>& g,
                       const std::vector<int>* warm_start) {
  const int n = n_;
  const int m = static_cast<int>(G.rows());
  const double tol = settings_.tolerance > 0.0 ? settings_.tolerance : 1e-9;
  const int max_iter = std::max(settings_.max_iterations, 1);
  m_used_ = m;
  ran_ = true;
  j_ready_ = false;
  int iterations = 0;
  int q = 0;
  for (int i = 0; i < m; ++i) is_active_[i] = 0;
  rownorm_.head(m).setConstant(-1.0);

  if (warm_start != nullptr && !warm_start->empty() && m > 0) {
    ensureJ(L, jsrc);
    for (const int i : *warm_start) {
      if (q >= n) break;
      if (i < 0 || i >= m || is_active_[i]) continue;
      np_.noalias() = -G.row(i).transpose();
      d_.noalias() = J_.transpose() * np_;
      const double dn = d_.norm();
      const double d2n = d_.tail(n - q).norm();
      if (!(d2n > kDependent * dn)) continue;  // dependent (or non-finite: found below)
      zstep_.noalias() = J_.rightCols(n - q) * d_.tail(n - q);
      addConstraint(q, d2n);
      act_idx_[q] = i;
      is_active_[i] = 1;
      ++q;
    }
    // A warm set whose multipliers are not all >= 0 is not a dual-feasible start: drop
    // the most negative one until it is (each drop is counted as an iteration).
    for (;;) {
      computeKktPoint(q, h, g);
      int worst = -1;
      double umin = 0.0;
      double umax = 0.0;
      for (int k = 0; k < q; ++k) umax = std::max(umax, std::abs(u_[k]));
      const double utol = -tol * std::max(1.0, umax);
      for (int k = 0; k < q; ++k) {
        if (u_[k] < utol && u_[k] < umin) {
          umin = u_[k];
          worst = k;
        }
      }
      if (worst < 0) break;
      dropConstraint(q, worst);
      ++iterations;
    }
    for (int k = 0; k < q; ++k) u_[k] = std::max(u_[k], 0.0);
  } else {
    unconstrainedMinimiser(L, h, z_);
  }

  QpStatus status = QpStatus::kOptimal;
  bool first_pass = true;
  bool slack_current = false;
  for (;;) {
    // Step 1: slacks of all rows; one gemv per full step is the main cost of an iteration.
    s_.head(m) = g;
    s_.head(m).noalias() -= G * z_;
    slack_current = true;
    if (first_pass) {
      first_pass = false;
      if (!std::isfinite((s_.head(m) * 0.0).sum()) || !std::isfinite((z_ * 0.0).sum())) {
        status = QpStatus::kNumericalError;
        break;
      }
    }
    const double zscale = 1.0 + z_.lpNorm<Eigen::Infinity>();
    int p = -1;
    double best = 0.0;
    for (int i = 0; i < m; ++i) {
      const double si = s_[i];
      if (si >= 0.0 || is_active_[i]) continue;
      const double nrm = rowNorm(G, i);
      if (si >= -tol * std::max(1.0, nrm * zscale)) continue;
      const double viol = nrm > 0.0 ? si / nrm : -kInf;
      if (viol < best || p < 0) {
        best = viol;
        p = i;
      }
    }
    if (p < 0) break;  // optimal
    if (iterations >= max_iter) {
      status = QpStatus::kMaxIterations;
      break;
    }

    // Step 2: make row p active, possibly after dropping rows (partial steps).
    ensureJ(L, jsrc);
    np_.noalias() = -G.row(p).transpose();
    act_idx_[q] = p;
    u_[q] = 0.0;
    double sp = s_[p];
    bool added = false;
    while (!added) {
      d_.noalias() = J_.transpose() * np_;
      const double d2n = q < n ? d_.tail(n - q).norm() : 0.0;
      const bool dependent = !(d2n > kDependent * d_.norm());
      if (!dependent) zstep_.noalias() = J_.rightCols(n - q) * d_.tail(n - q);
      if (q > 0) {
        rstep_.head(q) = d_.head(q);
        R_.topLeftCorner(q, q).triangularView<Eigen::Upper>().solveInPlace(rstep_.head(q));
      }
      // Partial step: the largest dual step that keeps the active multipliers >= 0.
      double t1 = kInf;
      int l = -1;
      for (int k = 0; k < q; ++k) {
        const double rk = rstep_[k];
        if (rk > 0.0) {
          const double ratio = std::max(u_[k], 0.0) / rk;
          if (ratio < t1) {
            t1 = ratio;
            l = k;
          }
        }
      }
      // Full step: the primal step that makes row p hold with equality.
      const double t2 = dependent ? kInf : -sp / (d2n * d2n);
      if (t1 == kInf && t2 == kInf) {
        status = QpStatus::kInfeasible;
        break;
      }
      if (!std::isfinite(t2) && !std::isfinite(t1)) {
        status = QpStatus::kNumericalError;
        break;
      }
      const double t = std::min(t1, t2);
      if (t2 < kInf) {
        z_.noalias() += t * zstep_;
        slack_current = false;
      }
      if (q > 0) u_.head(q).noalias() -= t * rstep_.head(q);
      u_[q] += t;
      ++iterations;
      if (t2 <= t1) {
        addConstraint(q, d2n);
        is_active_[p] = 1;
        ++q;
        added = true;
      } else {
        dropConstraint(q, l);
        if (iterations >= max_iter) {
          status = QpStatus::kMaxIterations;
          break;
        }
        sp = g[p] + np_.dot(z_);
      }
    }
    if (status != QpStatus::kOptimal) break;
  }
  if (!std::isfinite((z_ * 0.0).sum())) status = QpStatus::kNumericalError;
  finish(status, q, iterations, H, h, G, g, slack_current);
  return status;
}

void QpSolver::finish(QpStatus status, int q, int iterations,
                      const Eigen::Ref<const Eigen::MatrixXd>& H,
                      const Eigen::Ref<const Eigen::VectorXd>& h,
                      const Eigen::Ref<const Eigen::MatrixXd>& G,
                      const Eigen::Ref<const Eigen::VectorXd>& g, bool slack_current) {
  const int m = m_used_;
  lambda_.head(m).setZero();
  active_.clear();
  for (int k = 0; k < q; ++k) {
    const int i = act_idx_[k];
    lambda_[i] = std::max(u_[k], 0.0);
    active_.push_back(i);
  }
  if (!slack_current) {
    s_.head(m) = g;
    s_.head(m).noalias() -= G * z_;
  }
  info_.status = status;
  info_.iterations = iterations;
  // Residuals from the data (not from the factorisation), so that they say what holds.
  w_.noalias() = H * z_;
  info_.objective = 0.5 * z_.dot(w_) + h.dot(z_);
  w_ += h;
  for (int k = 0; k < q; ++k) w_.noalias() += lambda_[act_idx_[k]] * G.row(act_idx_[k]).transpose();
  info_.stationarity = w_.lpNorm<Eigen::Infinity>();
  double primal = 0.0;
  double compl_ = 0.0;
  for (int i = 0; i < m; ++i) primal = std::max(primal, -s_[i]);
  for (int k = 0; k < q; ++k) {
    const int i = act_idx_[k];
    compl_ = std::max(compl_, std::abs(lambda_[i] * s_[i]));
  }
  info_.primal = primal;
  info_.dual = 0.0;
  info_.complementarity = compl_;
}

}  // namespace npe

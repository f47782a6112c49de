// Goldfarb-Idnani dual active-set method, see qp_solver.h. Internally rows are written in
// the ">=" form of the paper: n_i' z >= b_i with n_i = -G_i', b_i = -g_i, so that the
// slack s_i = g_i - G_i z is >= 0 when row i holds and the multipliers u >= 0 satisfy
// H z + h = N u, i.e. H z + h + G_A' lambda = 0 with lambda = u.
#include "npe_control/core/qp_solver.h"

#include "npe_control/core/finite.h"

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
// Below this many variables solve() forms J = L^-T at the first add, as the product
// form's triangular solves (serial chains of n steps) cost more than the explicit
// updates there (measured: LIPMWALK, n = 16). solveFactorized() has L^-T and L^-1 and
// multiplies, so it keeps the product form at any size.
constexpr int kProductFormMinN = 24;

// The kernels below work on the factors column by column with axpys (contiguous, and
// vectorised by the compiler) or dots. At the sizes of a controller QP (tens of
// variables) Eigen's blocked triangular routines spend most of their time in the panel
// bookkeeping and the call of one gemv per panel of 8.

// y(0:len) -= a * x(0:len)
inline void axpyMinus(double a, const double* __restrict x, double* __restrict y, int len) {
  for (int i = 0; i < len; ++i) y[i] -= a * x[i];
}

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
// -(J(:i, :i) L(i, :i)') / L(i, i) above the diagonal, a sum of the columns already done;
// 1 / L(i, i) on it; 0 below.
void invertTransposed(const Eigen::MatrixXd& L, Eigen::MatrixXd& J) {
  const int n = static_cast<int>(L.rows());
  J.setZero();
  double* jd = J.data();
  for (int i = 0; i < n; ++i) {
    const double inv = 1.0 / L(i, i);
    double* ci = jd + static_cast<std::ptrdiff_t>(i) * n;
    for (int k = 0; k < i; ++k) {
      const double c = L(i, k) * inv;
      if (c != 0.0) axpyMinus(c, jd + static_cast<std::ptrdiff_t>(k) * n, ci, k + 1);
    }
    ci[i] = inv;
  }
}

// x = L^-1 x (L lower, dinv = 1 / diag(L)): column sweep, so that the chain from x_j to
// x_{j+1} is one multiply-subtract rather than a dot and a division.
void solveLower(const Eigen::MatrixXd& L, const Eigen::VectorXd& dinv, Eigen::VectorXd& x) {
  const int n = static_cast<int>(L.rows());
  double* xp = x.data();
  for (int j = 0; j < n; ++j) {
    const double xj = xp[j] * dinv[j];
    xp[j] = xj;
    if (xj != 0.0) {
      axpyMinus(xj, L.data() + static_cast<std::ptrdiff_t>(j) * n + j + 1, xp + j + 1, n - j - 1);
    }
  }
}

// x = U^-1 x (U upper, dinv = 1 / diag(U)), column sweep from the last column.
void solveUpper(const Eigen::MatrixXd& U, const Eigen::VectorXd& dinv, Eigen::VectorXd& x) {
  const int n = static_cast<int>(U.rows());
  double* xp = x.data();
  for (int j = n - 1; j >= 0; --j) {
    const double xj = xp[j] * dinv[j];
    xp[j] = xj;
    if (xj != 0.0) axpyMinus(xj, U.data() + static_cast<std::ptrdiff_t>(j) * n, xp, j);
  }
}

// x = L^-T x (L lower, dinv = 1 / diag(L)) by dots down the columns of L: no copy of L'
// needed, for the one solve of a cold start.
void solveLowerTransposed(const Eigen::MatrixXd& L, const Eigen::VectorXd& dinv,
                          Eigen::VectorXd& x) {
  const int n = static_cast<int>(L.rows());
  for (int j = n - 1; j >= 0; --j) {
    const int len = n - j - 1;
    x[j] = (x[j] - L.col(j).tail(len).dot(x.tail(len))) * dinv[j];
  }
}

// out = U x (U upper, out and x distinct).
void multiplyUpper(const Eigen::MatrixXd& U, const Eigen::VectorXd& x, Eigen::VectorXd& out) {
  const int n = static_cast<int>(U.rows());
  out.setZero();
  for (int k = 0; k < n; ++k) {
    const double xk = x[k];
    if (xk != 0.0) axpyMinus(-xk, U.data() + static_cast<std::ptrdiff_t>(k) * n, out.data(), k + 1);
  }
}

// out = M x (M lower, out and x distinct).
void multiplyLower(const Eigen::MatrixXd& M, const Eigen::VectorXd& x, Eigen::VectorXd& out) {
  const int n = static_cast<int>(M.rows());
  out.setZero();
  for (int k = 0; k < n; ++k) {
    const double xk = x[k];
    if (xk != 0.0) {
      axpyMinus(-xk, M.data() + static_cast<std::ptrdiff_t>(k) * n + k, out.data() + k, n - k);
    }
  }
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
  Linvf_.setZero(n_, n_);
  Lt_.setZero(n_, n_);
  dinv_.setZero(n_);
  J_.setZero(n_, n_);
  V_.setZero(n_, n_);
  beta_.setZero(n_);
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
  j_explicit_ = false;
  factorized_ = false;
}

bool QpSolver::checkSizes(const Eigen::Ref<const Eigen::VectorXd>& h,
                          const Eigen::Ref<const Eigen::MatrixXd>& G,
                          const Eigen::Ref<const Eigen::VectorXd>& g) const {
  return n_ > 0 && h.size() == n_ && G.cols() == n_ && G.rows() <= m_max_ && g.size() == G.rows();
}

bool QpSolver::factorize(const Eigen::Ref<const Eigen::MatrixXd>& H) {
  factorized_ = false;
  if (n_ <= 0 || H.rows() != n_ || H.cols() != n_ || !allFiniteFast(H)) return false;
  if (choleskyLower(H, Lf_, w_) != 0) return false;
  invertTransposed(Lf_, J0f_);
  Linvf_ = J0f_.transpose();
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
  } else if (!allFiniteFast(H) || !allFiniteFast(h)) {
    status = QpStatus::kNumericalError;
  } else {
    const int chol = choleskyLower(H, L_, w_);
    if (chol == 0) {
      lt_ready_ = false;
      dinv_ = L_.diagonal().cwiseInverse();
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
  } else if (!allFiniteFast(h)) {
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

double QpSolver::rowNorm(const Eigen::Ref<const Eigen::MatrixXd>& G, int i) {
  double r = rownorm_[i];
  if (r < 0.0) {
    r = G.row(i).norm();
    rownorm_[i] = r;
  }
  return r;
}

// Product form: until the first drop, J = L^-T P_0 .. P_{q-1} is kept as the Householder
// vectors of its reflections and applied to vectors: L^-T and L^-1 by multiplication
// with the factors of factorize(), or by triangular solves with L in solve(). An add then
// costs two triangular products and q short reflections instead of a gemv with J, the
// primal step and the rank-1 update of J's trailing columns; a warm start whose rows
// are all kept (the common controller tick) never forms J at all. Past n/3 active rows
// the reflections cost more than the explicit updates, and J is formed.
bool QpSolver::productFormPays(int q) const {
  return 3 * q <= n_ && (jsrc_ == JSource::kFromFactorized || n_ >= kProductFormMinN);
}

// out = J' x (out and x distinct).
void QpSolver::applyJt(const Eigen::VectorXd& x, Eigen::VectorXd& out, int q) const {
  if (j_explicit_) {
    out.noalias() = J_.transpose() * x;
    return;
  }
  if (jsrc_ == JSource::kFromFactorized) {
    multiplyLower(Linvf_, x, out);
  } else {
    out = x;
    solveLower(*L_cur_, dinv_, out);
  }
  for (int j = 0; j < q; ++j) {
    if (beta_[j] == 0.0) continue;
    const int len = n_ - j;
    auto vj = V_.col(j).tail(len);
    auto oj = out.tail(len);
    oj -= (beta_[j] * vj.dot(oj)) * vj;
  }
}

// out = J y (out and y distinct); y is overwritten in the product form.
void QpSolver::applyJ(Eigen::VectorXd& y, Eigen::VectorXd& out, int q) {
  if (j_explicit_) {
    out.noalias() = J_ * y;
    return;
  }
  for (int j = q - 1; j >= 0; --j) {
    if (beta_[j] == 0.0) continue;
    const int len = n_ - j;
    auto vj = V_.col(j).tail(len);
    auto yj = y.tail(len);
    yj -= (beta_[j] * vj.dot(yj)) * vj;
  }
  if (jsrc_ == JSource::kFromFactorized) {
    multiplyUpper(J0f_, y, out);
  } else {
    if (!lt_ready_) {
      Lt_ = L_cur_->transpose();
      lt_ready_ = true;
    }
    solveUpper(Lt_, dinv_, y);
    out = y;
  }
}

// Form J explicitly: L^-T, then the pending reflections on its trailing columns.
void QpSolver::materializeJ(int q) {
  if (j_explicit_) return;
  if (jsrc_ == JSource::kFromL) {
    invertTransposed(*L_cur_, J_);
  } else {
    J_ = J0f_;
  }
  for (int j = 0; j < q; ++j) {
    if (beta_[j] == 0.0) continue;
    const int len = n_ - j;
    w_.noalias() = J_.rightCols(len) * V_.col(j).tail(len);
    w_ *= beta_[j];
    const double* __restrict wp = w_.data();
    const double* vp = V_.col(j).data();
    for (int c = j; c < n_; ++c) {
      const double vc = vp[c];
      if (vc == 0.0) continue;
      double* __restrict cj = J_.data() + static_cast<std::ptrdiff_t>(c) * n_;
      for (int i = 0; i < n_; ++i) cj[i] -= vc * wp[i];
    }
  }
  j_explicit_ = true;
}

// d_ = J' n_p is current, and with an explicit J also zstep_ = J2 d2. One Householder
// reflection P on the trailing columns J2 = J(:, q:) maps d2 to alpha e_0, so that
// J' n_p = [d1; alpha; 0] and R gains the column [d1; alpha]. In the product form P is
// stored; otherwise J2 P = J2 - beta (J2 v) v' with J2 v = J2 d2 - alpha J2 e0 =
// zstep - alpha J(:, q): the primal step already paid for most of it.
void QpSolver::addConstraint(int q, double d2_norm) {
  const int p = n_ - q;
  const double x0 = d_[q];
  const double alpha = x0 >= 0.0 ? -d2_norm : d2_norm;
  R_.col(q).head(q) = d_.head(q);
  if (p <= 1) {
    R_(q, q) = x0;
    beta_[q] = 0.0;
    return;
  }
  R_(q, q) = alpha;
  const double v0 = x0 - alpha;
  const double beta = 1.0 / (d2_norm * (d2_norm + std::abs(x0)));
  if (!j_explicit_) {
    V_(q, q) = v0;
    V_.col(q).tail(p - 1) = d_.tail(p - 1);
    beta_[q] = beta;
    return;
  }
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
}

// zstep_ = J2 d2 for the d_ = J' n_p of the candidate.
void QpSolver::primalStep(int q) {
  if (j_explicit_) {
    zstep_.noalias() = J_.rightCols(n_ - q) * d_.tail(n_ - q);
    return;
  }
  v_.head(q).setZero();
  v_.tail(n_ - q) = d_.tail(n_ - q);
  applyJ(v_, zstep_, q);
}

// Remove active entry k (0 <= k < q) and the candidate slot shifts with it: act_idx_ and
// u_ hold q + 1 entries (the last one is the row being added). R becomes upper Hessenberg
// from column k on; Givens rotations on rows (j, j+1) of R and columns (j, j+1) of J
// restore the triangle.
void QpSolver::dropConstraint(int& q, int k) {
  materializeJ(q);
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

// Drop active entry k of a warm start (no candidate row pending). In the product form the
// reflections of the entries before k do not depend on the later ones, so those are
// added again: a few triangular solves instead of forming J for the Givens sweep.
// Returns the number of rows removed: more than 1 only if rounding makes a re-added row
// dependent (it was independent of a larger set), which a warm start may drop.
int QpSolver::dropWarmRow(int& q, int k, const Eigen::Ref<const Eigen::MatrixXd>& G) {
  if (j_explicit_) {
    dropConstraint(q, k);
    return 1;
  }
  is_active_[act_idx_[k]] = 0;
  int removed = 1;
  const int old_q = q;
  q = k;
  for (int j = k + 1; j < old_q; ++j) {
    const int i = act_idx_[j];
    np_.noalias() = -G.row(i).transpose();
    applyJt(np_, d_, q);
    const double d2n = d_.tail(n_ - q).norm();
    if (!(d2n > kDependent * d_.norm())) {
      is_active_[i] = 0;
      ++removed;
      continue;
    }
    addConstraint(q, d2n);
    act_idx_[q] = i;
    ++q;
  }
  return removed;
}

// Minimiser of the objective on {G_A z = g_A} and its multipliers from the factorisation:
// with c = R^-T b (b = -g_A) and w = J' h: z = J1 c - J2 w2, u = R^-1 (c + w1).
void QpSolver::computeKktPoint(int q, const Eigen::Ref<const Eigen::VectorXd>& h,
                               const Eigen::Ref<const Eigen::VectorXd>& g) {
  w_ = h;
  applyJt(w_, d_, q);  // w, kept in d_
  for (int k = 0; k < q; ++k) rstep_[k] = -g[act_idx_[k]];
  if (q > 0) {
    R_.topLeftCorner(q, q).triangularView<Eigen::Upper>().transpose().solveInPlace(rstep_.head(q));
  }
  // z = J [c; -w2]
  v_.head(q) = rstep_.head(q);
  v_.tail(n_ - q) = -d_.tail(n_ - q);
  applyJ(v_, z_, q);
  if (q > 0) {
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
  L_cur_ = &L;
  jsrc_ = jsrc;
  j_explicit_ = false;
  int iterations = 0;
  int q = 0;
  for (int i = 0; i < m; ++i) is_active_[i] = 0;
  rownorm_.head(m).setConstant(-1.0);

  if (warm_start != nullptr && !warm_start->empty() && m > 0) {
    for (const int i : *warm_start) {
      if (q >= n) break;
      if (i < 0 || i >= m || is_active_[i]) continue;
      if (!productFormPays(q)) materializeJ(q);
      np_.noalias() = -G.row(i).transpose();
      applyJt(np_, d_, q);
      const double dn = d_.norm();
      const double d2n = d_.tail(n - q).norm();
      if (!(d2n > kDependent * dn)) continue;  // dependent (or non-finite: found below)
      if (j_explicit_) primalStep(q);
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
      iterations += dropWarmRow(q, worst, G);
    }
    for (int k = 0; k < q; ++k) u_[k] = std::max(u_[k], 0.0);
  } else {
    // z = -H^-1 h = -L^-T L^-1 h
    if (jsrc == JSource::kFromFactorized) {
      w_ = -h;
      multiplyLower(Linvf_, w_, v_);
      multiplyUpper(J0f_, v_, z_);
    } else {
      z_ = -h;
      solveLower(L, dinv_, z_);
      solveLowerTransposed(L, dinv_, z_);
    }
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
    if (!productFormPays(q)) materializeJ(q);
    np_.noalias() = -G.row(p).transpose();
    act_idx_[q] = p;
    u_[q] = 0.0;
    double sp = s_[p];
    bool added = false;
    while (!added) {
      applyJt(np_, d_, q);
      const double d2n = q < n ? d_.tail(n - q).norm() : 0.0;
      const bool dependent = !(d2n > kDependent * d_.norm());
      if (!dependent) primalStep(q);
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
  double dual = 0.0;  // the most negative active multiplier before the clip at 0
  for (int k = 0; k < q; ++k) {
    const int i = act_idx_[k];
    dual = std::max(dual, -u_[k]);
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
  info_.dual = dual;
  info_.complementarity = compl_;
}

}  // namespace npe

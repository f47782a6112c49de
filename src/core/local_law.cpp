#include "npe_control/core/local_law.h"

#include "npe_control/core/finite.h"
#include "npe_control/core/timing.h"

#include <Eigen/Dense>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

namespace npe {
namespace {

// The smallest float >= x (x >= 0 a norm computed in double; 1e-6 covers its rounding).
float roundUp(double x) {
  float f = static_cast<float>(x * (1.0 + 1e-6));
  if (static_cast<double>(f) < x) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}

// float(x), with magnitudes below the smallest normal float flushed to 0: a subnormal
// operand slows the checks' float-to-double conversions by orders of magnitude (the
// deviation bounds are computed from the stored values, so they include the flush).
float toFloat(double x) {
  const float f = static_cast<float>(x);
  return std::fabs(f) < std::numeric_limits<float>::min() ? 0.0f : f;
}

// The largest float <= x (x > 0).
float roundDown(double x) {
  float f = static_cast<float>(x);
  if (static_cast<double>(f) > x) f = std::nextafter(f, 0.0f);
  return f;
}

// TableElement::lin of one step from its A, B (12 x 12, 12 x 4; layout in local_law.h).
// (A double is stored as it is, a float by toFloat().)
double store(double x, double*) { return x; }
float store(double x, float*) { return toFloat(x); }
template <typename T>
void packLinearisation(const Matrix12& A, const Matrix12x4& B, T* out) {
  for (int i = 0; i < 3; ++i, out += 10) {  // v rows
    for (int j = 0; j < 6; ++j) out[j] = store(A(kVx + i, kRoll + j), out);
    for (int j = 0; j < kNu; ++j) out[6 + j] = store(B(kVx + i, j), out);
  }
  for (int i = 0; i < 3; ++i, out += 8) {  // euler rows
    out[0] = store(A(kRoll + i, kRoll), out);
    out[1] = store(A(kRoll + i, kPitch), out);
    for (int j = 0; j < 3; ++j) out[2 + j] = store(A(kRoll + i, kWx + j), out);
    for (int j = 0; j < 3; ++j) out[5 + j] = store(B(kRoll + i, 1 + j), out);
  }
  for (int i = 0; i < 3; ++i, out += 6) {  // w rows
    for (int j = 0; j < 3; ++j) out[j] = store(A(kWx + i, kWx + j), out);
    for (int j = 0; j < 3; ++j) out[3 + j] = store(B(kWx + i, 1 + j), out);
  }
}

// Whether A, B on the 9 entries are exactly what TableElement::lin and the layout's constants
// make of them: dv+/dv the diagonal velocity_decay, d[roll pitch yaw]+/d yaw = (0, 0, 1)
// and the blocks it leaves out zero.
bool hasLinStructure(const Matrix12& A, const Matrix12x4& B, const Eigen::Vector3d& decay) {
  Eigen::Matrix3d vv = A.block<3, 3>(kVx, kVx);
  const bool decays = vv.diagonal() == decay;
  vv.diagonal().setZero();
  return decays && vv.isZero(0.0) && A.block<6, 3>(kRoll, kVx).isZero(0.0) &&
         A.block<3, 3>(kWx, kRoll).isZero(0.0) && B.block<6, 1>(kRoll, 0).isZero(0.0) &&
         A(kRoll, kYaw) == 0.0 && A(kPitch, kYaw) == 0.0 && A(kYaw, kYaw) == 1.0;
}

// Bounds dev on |row of (float law's entry map - double law's)| per entry (dev_x) from the
// float recursion alone, without the double law's map. With D_k = z_k - z*_k (the two
// recursions of linEntryMap, float and double), A, B the double law's steps on the 9 entries
// and dA, dB the float steps less them, dW the float law's [K k] less the double law's:
//   D_0 = 0,  D_{k+1} = A D_k + dA z_k + B dW_k + dB (W_k + the unit columns of tau_d),
// so that row by row |D_{k+1} i| <= sum_j |A_ij| |D_k j| + |dA_ij| |z_k j| + sum_l |B_il|
// |dW_k l| + |dB_il| (|W_k l| + [l a torque]) (the triangle inequality; f_d's gain is the
// same in both).
// |dW row| is the inputs' deviation du (dev_u before rounding up), zn the float recursion's
// row norms (linEntryMap's row_norms), w the float law's [K k]. x_nom's rounding adds to the
// constant column.
void floatMapDeviation(const Eigen::VectorXd& lin, const Eigen::VectorXd& lin_float,
                       const StateRowLayout& layout, const Eigen::VectorXd& du,
                       const TableElement::RowMatrix& w, const Eigen::VectorXd& zn,
                       const Eigen::VectorXd& x_nom, const Eigen::VectorXd& x_nom_float,
                       Eigen::VectorXf& dev) {
  const int N = static_cast<int>(lin.size()) / kLinFloatsPerStep, ne = layout.entries();
  double d[kLinStates] = {}, dn[kLinStates];
  for (int k = 0; k < N; ++k) {
    const double* a = lin.data() + kLinFloatsPerStep * k;
    const double* af = lin_float.data() + kLinFloatsPerStep * k;
    const double* z = zn.data() + kLinStates * k;
    double wn[kNu];
    // |W_k l| (+ 1 for tau_d's unit column on the torques).
    for (int l = 0; l < kNu; ++l) wn[l] = w.row(kNu * k + l).norm() + (l > 0 ? 1.0 : 0.0);
    const double* dw = du.data() + kNu * k;
    // Coefficient c (double a[c], float af[c]) on a row of norms |D| (dz) and |z| (zz).
    auto term = [&](int c, double dz, double zz) {
      return std::fabs(a[c]) * dz + std::fabs(af[c] - a[c]) * zz;
    };
    for (int i = 0; i < 3; ++i, a += 10, af += 10) {  // v: decay, [euler w] 3..8, u0..u3
      double t = std::fabs(layout.velocity_decay[i]) * d[i] +
                 std::fabs(layout.velocity_decay_float[i] - layout.velocity_decay[i]) * z[i];
      for (int j = 0; j < 6; ++j) t += term(j, d[3 + j], z[3 + j]);
      for (int l = 0; l < kNu; ++l) t += term(6 + l, dw[l], wn[l]);
      dn[i] = t;
    }
    for (int i = 0; i < 3; ++i, a += 8, af += 8) {  // euler: roll, pitch (yaw: 1), w, u1..u3
      double t = term(0, d[3], z[3]) + term(1, d[4], z[4]) + (i == 2 ? d[5] : 0.0);
      for (int j = 0; j < 3; ++j) t += term(2 + j, d[6 + j], z[6 + j]);
      for (int l = 0; l < 3; ++l) t += term(5 + l, dw[1 + l], wn[1 + l]);
      dn[3 + i] = t;
    }
    for (int i = 0; i < 3; ++i, a += 6, af += 6) {  // w: w, u1..u3
      double t = 0.0;
      for (int j = 0; j < 3; ++j) t += term(j, d[6 + j], z[6 + j]);
      for (int l = 0; l < 3; ++l) t += term(3 + l, dw[1 + l], wn[1 + l]);
      dn[6 + i] = t;
    }
    std::copy(dn, dn + kLinStates, d);
    for (int q = 0; q < ne; ++q) {
      const int i = ne * k + q;
      dev[i] = roundUp(d[layout.entry_state[q] - kLinFirst] + std::fabs(x_nom_float[i] - x_nom[i]));
    }
  }
}

// M X = B in place for the rows r0..n-1 of a lower triangular M and columns [c0, c0 + cols)
// of X, rows x + row * ldx (ldx < 0 walks the rows backwards), reading only M's rows and
// columns from r0: forward substitution, each row of X from the rows above it. M is packed
// row-major with each entry twice (m2[2 (n i + j)] = m2[2 (n i + j) + 1] = M_ij, j <= i: an
// entry times two columns is one product), inv_diag[i] = 1 / M_ii. Four rows and four
// columns at a time keep eight pairs of sums in registers (Eigen's blocked solve spends more
// on packing than on arithmetic at these sizes: n = 4 N rows, ~90 columns).
void solveLowerRows(const double* m2, const double* inv_diag, int n, int r0, double* x, long ldx,
                    int c0, int cols) {
  auto at = [m2, n](int i, int j) { return m2 + 2 * (static_cast<long>(n) * i + j); };
  int i = r0;
#if defined(__SSE2__)
  for (; i + 4 <= n; i += 4) {
    double* xi[4] = {x + ldx * i + c0, x + ldx * (i + 1) + c0, x + ldx * (i + 2) + c0,
                     x + ldx * (i + 3) + c0};
    const double* mi[4] = {at(i, 0), at(i + 1, 0), at(i + 2, 0), at(i + 3, 0)};
    // Row r's block after the sums: (x - acc - sum_q<r M_{i+r, i+q} v_q) / M_{i+r, i+r}.
    auto finish = [&](int r, int c, __m128d acc, const __m128d* v_prev, int stride) {
      __m128d t = _mm_sub_pd(_mm_loadu_pd(xi[r] + c), acc);
      for (int q = 0; q < r; ++q)
        t = _mm_sub_pd(t, _mm_mul_pd(_mm_load_pd(mi[r] + 2 * (i + q)), v_prev[q * stride]));
      const __m128d v = _mm_mul_pd(t, _mm_set1_pd(inv_diag[i + r]));
      _mm_storeu_pd(xi[r] + c, v);
      return v;
    };
    int c = 0;
    for (; c + 4 <= cols; c += 4) {
      __m128d acc[4][2];
      for (auto& a : acc) a[0] = a[1] = _mm_setzero_pd();
      for (int j = r0; j < i; ++j) {
        const double* xj = x + ldx * j + c0 + c;
        const __m128d y0 = _mm_loadu_pd(xj), y1 = _mm_loadu_pd(xj + 2);
        for (int r = 0; r < 4; ++r) {
          acc[r][0] = _mm_add_pd(acc[r][0], _mm_mul_pd(_mm_load_pd(mi[r] + 2 * j), y0));
          acc[r][1] = _mm_add_pd(acc[r][1], _mm_mul_pd(_mm_load_pd(mi[r] + 2 * j), y1));
        }
      }
      __m128d v[4][2];
      for (int r = 0; r < 4; ++r)
        for (int h = 0; h < 2; ++h) v[r][h] = finish(r, c + 2 * h, acc[r][h], &v[0][h], 2);
    }
    for (; c + 2 <= cols; c += 2) {
      __m128d acc[4] = {_mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd()};
      for (int j = r0; j < i; ++j) {
        const __m128d y = _mm_loadu_pd(x + ldx * j + c0 + c);
        for (int r = 0; r < 4; ++r)
          acc[r] = _mm_add_pd(acc[r], _mm_mul_pd(_mm_load_pd(mi[r] + 2 * j), y));
      }
      __m128d v[4];
      for (int r = 0; r < 4; ++r) v[r] = finish(r, c, acc[r], v, 1);
    }
    for (; c < cols; ++c) {
      double acc[4] = {0.0, 0.0, 0.0, 0.0};
      for (int j = r0; j < i; ++j) {
        const double y = x[ldx * j + c0 + c];
        for (int r = 0; r < 4; ++r) acc[r] += mi[r][2 * j] * y;
      }
      double v[4];
      for (int r = 0; r < 4; ++r) {
        double t = xi[r][c] - acc[r];
        for (int q = 0; q < r; ++q) t -= mi[r][2 * (i + q)] * v[q];
        v[r] = t * inv_diag[i + r];
        xi[r][c] = v[r];
      }
    }
  }
#endif
  for (; i < n; ++i) {
    double* xi = x + ldx * i + c0;
    for (int c = 0; c < cols; ++c) {
      double t = xi[c];
      for (int j = r0; j < i; ++j) t -= *at(i, j) * x[ldx * j + c0 + c];
      xi[c] = t * inv_diag[i];
    }
  }
}

// sum_k<len a[k] b[k].
double dotPrefix(const double* a, const double* b, int len) {
  int k = 0;
  double sum = 0.0;
#if defined(__SSE2__)
  __m128d s0 = _mm_setzero_pd(), s1 = _mm_setzero_pd();
  for (; k + 4 <= len; k += 4) {
    s0 = _mm_add_pd(s0, _mm_mul_pd(_mm_loadu_pd(a + k), _mm_loadu_pd(b + k)));
    s1 = _mm_add_pd(s1, _mm_mul_pd(_mm_loadu_pd(a + k + 2), _mm_loadu_pd(b + k + 2)));
  }
  s0 = _mm_add_pd(s0, s1);
  sum = _mm_cvtsd_f64(s0) + _mm_cvtsd_f64(_mm_unpackhi_pd(s0, s0));
#endif
  for (; k < len; ++k) sum += a[k] * b[k];
  return sum;
}

// The lower Cholesky factor of P H P (P: the reversal of the variable order) into l (n x n
// row-major; entries above the diagonal are not written), column by column: the entries
// below a pivot are independent dot products of row prefixes already done. False if P H P
// is not positive definite (a pivot not > 0).
bool reversedCholesky(const Eigen::MatrixXd& h, double* l) {
  const int n = static_cast<int>(h.rows());
  auto row = [l, n](int i) { return l + static_cast<long>(n) * i; };
  for (int j = 0; j < n; ++j) {
    double* lj = row(j);
    const double s = h(n - 1 - j, n - 1 - j) - dotPrefix(lj, lj, j);
    if (!(s > 0.0) || !std::isfinite(s)) return false;
    lj[j] = std::sqrt(s);
    const double inv = 1.0 / lj[j];
    for (int i = j + 1; i < n; ++i) {
      double* li = row(i);
      li[j] = (h(n - 1 - i, n - 1 - j) - dotPrefix(li, lj, j)) * inv;
    }
  }
  return true;
}

}  // namespace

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
    case BuildStatus::kModelStructure:
      return "model_reads_position";
  }
  return "unknown";
}

void computeTheta(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                  const Vector6& d, const Vector12& x0_nominal,
                  const Eigen::Ref<const Eigen::VectorXd>& refs_nominal, const Vector6& d_nominal,
                  Eigen::Ref<Eigen::VectorXd> theta) {
  theta.head<kNx>() = MpcProblem::stateError(x0, x0_nominal);
  const int n = static_cast<int>(refs_nominal.size()) / kRefPerStep;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < kRefPerStep; ++j) {
      const int i = kRefPerStep * k + j;
      const double dr = refs[kNx * k + kRefIndex[j]] - refs_nominal[i];
      theta[kNx + i] = kRefIndex[j] == kYaw ? wrapAngle(dr) : dr;
    }
  theta.segment<kNd>(thetaDisturbanceOffset(n)) = d - d_nominal;
}

void lawTheta(const double* theta, int horizon, double* out) {
  std::memcpy(out, theta + kLawThetaOffset, sizeof(double) * lawThetaSize(horizon));
  for (int k = 0; k < horizon; ++k)
    for (int a = 0; a < 3; ++a)
      out[kNx - kLawThetaOffset + kRefPerStep * k + a] -= theta[kPx + a];  // kRefIndex[a]
}

namespace {

// Sums of a law row's reference-position columns per axis: minus its columns of x0's position.
void referencePositionSums(const float* row, int horizon, double sum[3]) {
  sum[0] = sum[1] = sum[2] = 0.0;
  for (int k = 0; k < horizon; ++k) {
    const float* r = row + kNx - kLawThetaOffset + kRefPerStep * k;
    sum[0] += r[0];
    sum[1] += r[1];
    sum[2] += r[2];
  }
}

}  // namespace

void expandLawRow(const float* row, int horizon, double* out) {
  const int nl = lawThetaSize(horizon);
  for (int c = 0; c < nl; ++c) out[c + kLawThetaOffset] = row[c];
  double sum[3];
  referencePositionSums(row, horizon, sum);
  for (int a = 0; a < 3; ++a) out[kPx + a] = -sum[a];
}

double lawRowNorm(const float* row, int horizon) {
  const int nl = lawThetaSize(horizon);
  double n2 = 0.0;
  int c = 0;
#if defined(__SSE2__)
  __m128d s0 = _mm_setzero_pd(), s1 = _mm_setzero_pd();
  for (; c + 4 <= nl; c += 4) {
    const __m128 f = _mm_loadu_ps(row + c);
    const __m128d lo = _mm_cvtps_pd(f), hi = _mm_cvtps_pd(_mm_movehl_ps(f, f));
    s0 = _mm_add_pd(s0, _mm_mul_pd(lo, lo));
    s1 = _mm_add_pd(s1, _mm_mul_pd(hi, hi));
  }
  s0 = _mm_add_pd(s0, s1);
  n2 = _mm_cvtsd_f64(s0) + _mm_cvtsd_f64(_mm_unpackhi_pd(s0, s0));
#endif
  for (; c < nl; ++c) n2 += static_cast<double>(row[c]) * row[c];
  double sum[3];
  referencePositionSums(row, horizon, sum);
  for (int a = 0; a < 3; ++a) n2 += sum[a] * sum[a];
  return std::sqrt(n2);
}

ElementBuilder::ElementBuilder(const MpcProblem& problem)
    : problem_(problem),
      layout_(problem),
      qp_(problem.numInputs(), problem.numStateRows() + 2 * problem.numInputs(),
          problem.settings().qp),
      soft_qp_(problem) {
  qp_data_.resize(problem);
}

void ElementBuilder::setQpMaxIterations(int iterations) {
  QpSettings qs = qp_.settings();
  qs.max_iterations = iterations;
  qp_.setSettings(qs);
}

bool ElementBuilder::build(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
                           const Eigen::VectorXd& U, TableElement& e, BuildInfo& info,
                           DenseLaw* dense, const LocalQp* prebuilt,
                           const std::vector<int>* active_set,
                           const std::vector<int>* elastic_set) {
  info = BuildInfo();
  auto start = std::chrono::steady_clock::now();
  const int N = problem_.horizon(), n = problem_.numInputs();
  const int nt = thetaSize(N), nd0 = thetaDisturbanceOffset(N);
  const bool reuse = prebuilt && !inject_infeasible_ && prebuilt->H.rows() == n &&
                     prebuilt->Gamma.rows() == qp_data_.Gamma.rows();
  if (!reuse) buildQp(x0, refs, d, U);
  if (inject_infeasible_) {
    qp_point_.valid = false;
    // Ubar_0 <= -1 and -Ubar_0 <= -1: no Ubar satisfies both.
    const int ns = problem_.numStateRows();
    qp_data_.gamma0[ns] = -1.0;
    qp_data_.gamma0[ns + n] = -1.0;
  }
  const LocalQp& q = withElasticRows(reuse ? *prebuilt : qp_data_, elastic_, elastic_set);
  if (!active_set) {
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
  } else {
    for (int r : *active_set)
      if (r < 0 || r >= q.numRows()) {
        info.status = BuildStatus::kSingular;  // no such row: no KKT system to factorise
        return false;
      }
    info.local_qp_ms = elapsedMs(start);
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
  factor_.resize(n * n);
  if (!reversedCholesky(q.H, factor_.data())) {
    info.status = BuildStatus::kSingular;
    return false;
  }
  // Lr and Lr' (rows and columns reversed: the back substitution as a forward one on Y's
  // rows in reverse order) packed for solveLowerRows.
  lower_.resize(2 * n * n);
  upper_.resize(2 * n * n);
  lower_inv_.resize(n);
  upper_inv_.resize(n);
  auto lr = [&](int i, int j) { return factor_[n * i + j]; };
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j <= i; ++j) {
      lower_[2 * (n * i + j)] = lower_[2 * (n * i + j) + 1] = lr(i, j);
      upper_[2 * (n * i + j)] = upper_[2 * (n * i + j) + 1] = lr(n - 1 - j, n - 1 - i);
    }
    lower_inv_[i] = 1.0 / lr(i, i);
    upper_inv_[n - 1 - i] = lower_inv_[i];
  }
  // Columns of Y: [x0 (12) | r (7 per step) | d (6) | constant], as theta plus the constant
  // part.
  y_.resize(n, nt + 1);
  const long ld = y_.outerStride();
  y_.leftCols<kNx>() = q.Hx.colwise().reverse();
  y_.middleCols<kNd>(nd0) = q.Hd.colwise().reverse();
  y_.col(nt) = q.h0.reverse();
  for (int k = 0; k < N; ++k) {
    const int c = std::min(kNu * (k + 2), n), col = kNx + kRefPerStep * k;
    y_.block(0, col, n - c, kRefPerStep).setZero();
    for (int j = 0; j < kRefPerStep; ++j)
      y_.col(col + j).tail(c) = q.Hr.col(kNx * k + kRefIndex[j]).head(c).reverse();
  }
  // Two steps' blocks (14 columns) at a time from the later one's first nonzero row: the
  // earlier one's rows above its own are zero and stay zero.
  for (int k = 0; k < N; k += 2) {
    const int blocks = std::min(2, N - k), c = std::min(kNu * (k + blocks + 1), n);
    solveLowerRows(lower_.data(), lower_inv_.data(), n, n - c, y_.data(), ld, kNx + kRefPerStep * k,
                   kRefPerStep * blocks);
  }
  solveLowerRows(lower_.data(), lower_inv_.data(), n, 0, y_.data(), ld, 0, kNx);
  solveLowerRows(lower_.data(), lower_inv_.data(), n, 0, y_.data(), ld, nd0, kNd + 1);

  std::vector<int> active = active_set ? *active_set : qp_.activeSet();
  TableElement::RowMatrix& z = z_;
  Eigen::LDLT<Eigen::MatrixXd>& mf = mf_;
  auto factorActive = [&]() {
    const int na = static_cast<int>(active.size());
    if (na == 0) {
      z.resize(n, 0);
      return true;
    }
    z.resize(n, na);
    for (int i = 0; i < na; ++i) z.col(i) = q.Gamma.row(active[i]).reverse().transpose();
    solveLowerRows(lower_.data(), lower_inv_.data(), n, 0, z.data(), na, 0, na);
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
  solveLowerRows(upper_.data(), upper_inv_.data(), n, 0, y_.data() + (n - 1) * ld, -ld, 0, nt + 1);
  u_all_ = -y_.colwise().reverse();
  if (!allFiniteFast(u_all_) || !allFiniteFast(lam_)) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }
  // The state rows' recursion (TableElement::lin) skips the position: the rows of v,
  // attitude and rates of every A[k] must not read it (true of any model without a
  // position-dependent force).
  for (int k = 0; k < N; ++k)
    if (!q.nominal.A[k].block<kLinStates, 3>(kLinFirst, kPx).isZero(0.0)) {
      info.status = BuildStatus::kModelStructure;
      return false;
    }

  // Newton rows: H^-1 - H^-1 Ga' (Ga H^-1 Ga')^-1 Ga H^-1 (= Z (Z' H Z)^-1 Z') is symmetric,
  // so its first kNu rows are its columns for e_0..e_3: in the reversed order the unit
  // vectors e_{n-1-j}, through the same factors as the law's columns.
  newton_.setZero(n, kNu);
  for (int j = 0; j < kNu; ++j) newton_(n - 1 - j, j) = 1.0;
  solveLowerRows(lower_.data(), lower_inv_.data(), n, n - kNu, newton_.data(), kNu, 0, kNu);
  if (na > 0) {
    nz_.noalias() = z.transpose() * newton_;
    mf.solveInPlace(nz_);
    newton_.noalias() -= z * nz_;
  }
  solveLowerRows(upper_.data(), upper_inv_.data(), n, 0, newton_.data() + (n - 1) * kNu, -kNu, 0,
                 kNu);

  if (!allFiniteFast(newton_)) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }

  e.x0 = x0;
  e.refs.resize(kRefPerStep * N);
  for (int k = 0; k < N; ++k)
    for (int j = 0; j < kRefPerStep; ++j)
      e.refs[kRefPerStep * k + j] = refs[kNx * k + kRefIndex[j]];
  e.d = d;
  e.U = U;
  e.active = active;
  e.elastic = elastic_;
  e.k = u_all_.col(nt);
  e.l = lam_.col(nt);
  // Float law on lawTheta (no columns for x0's position; their deviation from the double
  // law's columns is in the bounds). Pinned inputs (an active bound row) have Ubar_j = k_j:
  // their rows of K are zero but for rounding and are not stored (the deviation bound covers
  // that rounding).
  std::vector<char>& pinned = pinned_;
  pinnedInputs(e, problem_.numStateRows(), pinned);
  const int free_inputs = static_cast<int>(std::count(pinned.begin(), pinned.end(), 0));
  const int nl = lawThetaSize(N);
  Eigen::RowVectorXd expanded(nt);
  e.K.resize(free_inputs, nl);
  e.dev_u.resize(n);
  du_.resize(n);
  for (int j = 0, row = 0; j < n; ++j) {
    if (pinned[j]) {
      du_[j] = u_all_.row(j).head(nt).norm();
    } else {
      for (int c = 0; c < nl; ++c) e.K(row, c) = toFloat(u_all_(j, kLawThetaOffset + c));
      expandLawRow(e.K.row(row).data(), N, expanded.data());
      du_[j] = (u_all_.row(j).head(nt) - expanded).norm();
      ++row;
    }
    e.dev_u[j] = roundUp(du_[j]);
  }
  e.L.resize(na, nl);
  for (int i = 0; i < na; ++i)
    for (int c = 0; c < nl; ++c) e.L(i, c) = toFloat(lam_(i, kLawThetaOffset + c));
  e.dev_l.resize(na);
  for (int i = 0; i < na; ++i) {
    expandLawRow(e.L.row(i).data(), N, expanded.data());
    e.dev_l[i] = roundUp((lam_.row(i).head(nt) - expanded).norm());
  }
  // The linearisation on the 9 entries kLinFirst.. (kLinFloatsPerStep per step).
  const int ne = layout_.entries();
  e.lin.resize(kLinFloatsPerStep * N);
  e.x_nom.resize(ne * N);
  for (int k = 0; k < N; ++k) {
    packLinearisation(q.nominal.A[k], q.nominal.B[k], e.lin.data() + kLinFloatsPerStep * k);
    for (int i = 0; i < ne; ++i)
      e.x_nom[ne * k + i] = toFloat(q.nominal.x[k + 1][layout_.entry_state[i]]);
  }
  e.diag_h.resize(n);
  for (int j = 0; j < n; ++j) e.diag_h[j] = roundDown(q.H(j, j));
  // The Newton rows in float (newton_ is their transpose in the reversed order). They move
  // the command only, after both tests have passed: no deviation bound.
  e.newton.resize(kNu, n);
  for (int i = 0; i < kNu; ++i)
    for (int c = 0; c < n; ++c) e.newton(i, c) = toFloat(newton_(n - 1 - c, i));
  // The float law's deviation from the double law (the exact A[k], B[k] on the 9 entries,
  // K, k, x*) per state entry. The exact A[k], B[k] have the zero blocks that
  // TableElement::lin leaves out and a diagonal dv+/dv (checked bit for bit): then a bound
  // from the float recursion alone (floatMapDeviation); else the double law's entry map by
  // the dense recursion, and its difference from the float law's.
  const Eigen::Vector3d fg = forceGain(problem_.model());
  lin_exact_.resize(kLinFloatsPerStep * N);
  bool structured = true;
  for (int k = 0; k < N; ++k) {
    packLinearisation(q.nominal.A[k], q.nominal.B[k], lin_exact_.data() + kLinFloatsPerStep * k);
    structured =
        structured && hasLinStructure(q.nominal.A[k], q.nominal.B[k], layout_.velocity_decay);
  }
  x_nom_.resize(ne * N);
  for (int k = 0; k < N; ++k)
    for (int i = 0; i < ne; ++i) x_nom_[ne * k + i] = q.nominal.x[k + 1][layout_.entry_state[i]];
  e.dev_x.resize(ne * N);
  if (structured) {
    zn_.resize(kLinStates * (N + 1));
    floatEntryMap(e, layout_, fg, t_float_, z_rec_, z_next_, w_rec_, lin_float_, x_nom_float_,
                  zn_.data());
    floatMapDeviation(lin_exact_, lin_float_, layout_, du_, w_rec_, zn_, x_nom_, x_nom_float_,
                      e.dev_x);
  } else {
    a9_.resize(N);
    b9_.resize(N);
    for (int k = 0; k < N; ++k) {
      a9_[k] = q.nominal.A[k].block<kLinStates, kLinStates>(kLinFirst, kLinFirst);
      b9_[k] = q.nominal.B[k].middleRows<kLinStates>(kLinFirst);
    }
    w_rec_ = u_all_;
    entryMap(a9_, b9_, w_rec_, x_nom_, fg, layout_, t_, z_rec_, z_next_);
    floatEntryMap(e, layout_, fg, t_float_, z_rec_, z_next_, w_rec_, lin_float_, x_nom_float_);
    for (int i = 0; i < ne * N; ++i) e.dev_x[i] = roundUp((t_float_.row(i) - t_.row(i)).norm());
  }

  e.screen = TableElement::Screening();
  e.screen.lnorm.resize(na);
  for (int i = 0; i < na; ++i)
    e.screen.lnorm[i] = bf16Up(roundUp(lawRowNorm(e.L.row(i).data(), N)));
  e.screen.unorm.setZero(n);
  for (int j = 0, row = 0; j < n; ++j)
    if (!pinned[j]) e.screen.unorm[j] = bf16Up(roundUp(lawRowNorm(e.K.row(row++).data(), N)));
  e.screen.xnorm.resize(ne * N);
  for (int i = 0; i < ne * N; ++i)
    e.screen.xnorm[i] = bf16Up(roundUp(t_float_.row(i).head(nt).norm()));
  e.screen.theta.setZero(nt);
  e.screen.lam.setZero(na);
  e.screen.ubar.setZero(n);
  e.screen.x.setZero(ne * N);
  info.law_ms = elapsedMs(start);
  if (!allFiniteFast(e.K) || !allFiniteFast(e.L) || !allFiniteFast(e.lin) ||
      !allFiniteFast(e.x_nom) || !allFiniteFast(e.dev_u) || !allFiniteFast(e.dev_l) ||
      !allFiniteFast(e.dev_x) || !e.screeningFinite() || !(e.diag_h.minCoeff() > 0.0f)) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }
  if (dense) denseLaw(q, active, *dense);
  return true;
}

const LocalQp& ElementBuilder::withElasticRows(const LocalQp& q, std::vector<int>& elastic,
                                               const std::vector<int>* given) {
  const NlpSettings& s = problem_.settings().nlp;
  const int ns = problem_.numStateRows();
  elastic.clear();
  if (!s.elastic) return q;
  if (given) {
    for (int i : *given)
      if (i >= 0 && i < ns && (elastic.empty() || i > elastic.back())) elastic.push_back(i);
  } else {
    // gamma0 = -g(X*, U*) on the state rows.
    for (int i = 0; i < ns; ++i)
      if (q.gamma0[i] < -s.accept_max_violation) elastic.push_back(i);
  }
  if (elastic.empty()) return q;
  // Row i's violation c = Gamma_i Ubar - gamma_i(theta), gamma_i(theta) = gamma0_i + Gx0_i
  // xbar0 + Gd0_i dbar, costs rho c + eps c^2 / 2: its gradient (rho + eps c) Gamma_i' adds
  // eps Gamma_i' Gamma_i to H, Gamma_i' (rho - eps gamma0_i) to h0 and -eps Gamma_i' times
  // its theta rows to Hx, Hd (gamma has no reference columns).
  elastic_qp_ = q;
  LocalQp& e = elastic_qp_;
  const double rho = s.elastic_linear, eps = s.elastic_quadratic;
  for (int i : elastic) {
    const Eigen::RowVectorXd g = q.Gamma.row(i);
    e.H.noalias() += eps * g.transpose() * g;
    e.h0 += (rho - eps * q.gamma0[i]) * g.transpose();
    e.Hx.noalias() -= eps * g.transpose() * q.Gx0.row(i);
    e.Hd.noalias() -= eps * g.transpose() * q.Gd0.row(i);
    e.Gamma.row(i).setZero();
    e.gamma0[i] = 1.0;
    e.Gx0.row(i).setZero();
    e.Gd0.row(i).setZero();
  }
  return e;
}

void ElementBuilder::buildQp(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
                             const Eigen::VectorXd& U) {
  QpPoint& c = qp_point_;
  if (c.valid && c.x0 == x0 && c.d == d && c.refs.size() == refs.size() && c.refs == refs &&
      c.U.size() == U.size() && c.U == U)
    return;
  buildLocalQp(problem_, x0, refs, d, U, qp_data_);
  c.x0 = x0;
  c.d = d;
  c.refs = refs;
  c.U = U;
  c.valid = true;
}

bool ElementBuilder::regionActiveSet(const Vector12& x0, const Eigen::VectorXd& refs,
                                     const Vector6& d, const Eigen::VectorXd& U,
                                     const Eigen::VectorXd& theta, std::vector<int>& active,
                                     BuildInfo& info, std::vector<int>* elastic) {
  info = BuildInfo();
  const auto start = std::chrono::steady_clock::now();
  const int N = problem_.horizon(), nd0 = thetaDisturbanceOffset(N);
  if (theta.size() != thetaSize(N) || !theta.allFinite()) {
    info.status = BuildStatus::kNonFinite;
    return false;
  }
  if (elastic) elastic->clear();
  buildQp(x0, refs, d, U);
  const LocalQp& q = qp_data_;
  // h(theta) = h0 + Hx xbar0 + Hr rbar + Hd dbar, gamma(theta) = gamma0 + Gx0 xbar0 + Gd0 dbar
  // (doc/formulation.md "Local QP"); rbar holds the kRefIndex entries of each step.
  h_at_ = q.h0 + q.Hx * theta.head<kNx>() + q.Hd * theta.segment<kNd>(nd0);
  for (int k = 0; k < N; ++k)
    for (int j = 0; j < kRefPerStep; ++j)
      h_at_ += q.Hr.col(kNx * k + kRefIndex[j]) * theta[kNx + kRefPerStep * k + j];
  gamma_at_ = q.gamma0 + q.Gx0 * theta.head<kNx>() + q.Gd0 * theta.segment<kNd>(nd0);
  // The point's own violated rows (an elastic NLP's) make every region of its QP a soft one.
  withElasticRows(q, elastic_);
  bool soft = !elastic_.empty();
  if (!soft) {
    info.qp_status = qp_.solve(q.H, h_at_, q.Gamma, gamma_at_);
    info.qp_iterations = qp_.info().iterations;
    soft = info.qp_status == QpStatus::kInfeasible && problem_.settings().nlp.elastic;
    if (info.qp_status == QpStatus::kOptimal) active = qp_.activeSet();
  }
  if (soft) {
    if (!elastic) {
      info.qp_status = QpStatus::kInfeasible;
    } else if (soft_qp_.solve(q, h_at_, gamma_at_)) {
      soft_qp_.sets(problem_.settings().nlp.accept_max_violation, active, *elastic);
      info.qp_status = QpStatus::kOptimal;
    } else {
      info.qp_status = QpStatus::kNumericalError;
    }
  }
  info.local_qp_ms = elapsedMs(start);
  if (info.qp_status != QpStatus::kOptimal) {
    info.status = BuildStatus::kQpFailed;
    return false;
  }
  return true;
}

void ElementBuilder::denseLaw(const LocalQp& q, const std::vector<int>& active, DenseLaw& out) {
  // The law in double precision with the slacks of the inactive state rows as the dense map
  // s = S theta + s0: s_r(theta) = gamma_r(theta) - Gamma_r (K theta + k), Gamma_r = sign *
  // BB row (12 k + index): the state rows come in +- pairs on the same state entry, and block
  // row k of BB is zero beyond 4 (k + 1) columns, so BB u_all is formed once per (step,
  // state entry) over the nonzero columns only.
  const int N = problem_.horizon(), nt = thetaSize(N), nd0 = thetaDisturbanceOffset(N);
  out.K = u_all_.leftCols(nt);
  out.k = u_all_.col(nt);
  out.L = lam_.leftCols(nt);
  out.l = lam_.col(nt);
  out.active = active;
  out.elastic = elastic_;
  out.inactive.clear();
  std::vector<char> is_active(q.numRows(), 0);
  for (int r : active) is_active[r] = 1;
  for (int r : elastic_) is_active[r] = 1;
  for (int r = 0; r < q.numRows(); ++r)
    if (!is_active[r]) out.inactive.push_back(r);
  const int ns = problem_.numStateRows(), per = problem_.rowsPerStep();
  const int ni_state = static_cast<int>(
      std::lower_bound(out.inactive.begin(), out.inactive.end(), ns) - out.inactive.begin());
  out.S.resize(ni_state, nt);
  out.s0.resize(ni_state);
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
    const int r = out.inactive[i];
    const StateRow& row = problem_.stateRows()[r % per];
    const auto gk = bbu_.row(kNx * (r / per) + row.index);
    out.S.row(i).head<kNx>() = q.Gx0.row(r) - row.sign * gk.head<kNx>();
    out.S.row(i).segment(kNx, nd0 - kNx) = -row.sign * gk.segment(kNx, nd0 - kNx);
    out.S.row(i).segment<kNd>(nd0) = q.Gd0.row(r) - row.sign * gk.segment<kNd>(nd0);
    out.s0[i] = q.gamma0[r] - row.sign * gk(nt);
  }
  out.diag_h = q.H.diagonal();
  out.newton = newton_.colwise().reverse().transpose();
}

void pinnedInputs(const TableElement& e, int num_state_rows, std::vector<char>& pinned) {
  const int n = static_cast<int>(e.U.size());
  pinned.assign(n, 0);
  for (int r : e.active) {
    const int j = r - num_state_rows;
    if (j >= 0) pinned[j < n ? j : j - n] = 1;
  }
}

void floatEntryMap(const TableElement& e, const StateRowLayout& layout,
                   const Eigen::Vector3d& force_gain, TableElement::RowMatrix& map,
                   TableElement::RowMatrix& z, TableElement::RowMatrix& z_next,
                   TableElement::RowMatrix& w, Eigen::VectorXd& lin, Eigen::VectorXd& x_nom,
                   double* row_norms) {
  const int n = static_cast<int>(e.U.size()), nt = e.thetaSize();
  // The stored law's inputs [K k] in theta (pinned inputs: [0 k]) and linearisation, in
  // double.
  w.resize(n, nt + 1);
  std::vector<char> pinned;
  pinnedInputs(e, layout.num_state_rows, pinned);
  for (int j = 0, row = 0; j < n; ++j) {
    if (pinned[j])
      w.row(j).head(nt).setZero();
    else
      expandLawRow(e.K.row(row++).data(), e.horizon(), w.row(j).data());
    w(j, nt) = e.k[j];
  }
  lin = e.lin.cast<double>();
  x_nom = e.x_nom.cast<double>();
  linEntryMap(lin.data(), e.horizon(), w, x_nom, force_gain, layout.velocity_decay_float, layout,
              map, z, z_next, row_norms);
}

namespace {
// z[0] = theta's entries kLinFirst.. of x0 (columns: theta, then the constant).
void startRecursion(int nt, TableElement::RowMatrix& z) {
  z.setZero(kLinStates, nt + 1);
  for (int i = 0; i < kLinStates; ++i) z(i, kLinFirst + i) = 1.0;
}

void storeEntries(const TableElement::RowMatrix& z, int k, const Eigen::VectorXd& x_nom,
                  const StateRowLayout& layout, TableElement::RowMatrix& map) {
  const int ne = layout.entries(), nt = static_cast<int>(z.cols()) - 1;
  for (int i = 0; i < ne; ++i) {
    map.row(ne * k + i) = z.row(layout.entry_state[i] - kLinFirst);
    map(ne * k + i, nt) += x_nom[ne * k + i];
  }
}
}  // namespace

void linEntryMap(const double* lin, int N, const TableElement::RowMatrix& w,
                 const Eigen::VectorXd& x_nom, const Eigen::Vector3d& force_gain,
                 const Eigen::Vector3d& velocity_decay, const StateRowLayout& layout,
                 TableElement::RowMatrix& map, TableElement::RowMatrix& z,
                 TableElement::RowMatrix& z_next, double* row_norms) {
  const int nt = static_cast<int>(w.cols()) - 1, nd0 = thetaDisturbanceOffset(N);
  startRecursion(nt, z);
  z_next.resize(kLinStates, nt + 1);
  map.resize(layout.entries() * N, nt + 1);
  auto storeNorms = [&](int k) {
    if (row_norms)
      for (int i = 0; i < kLinStates; ++i) row_norms[kLinStates * k + i] = z.row(i).norm();
  };
  storeNorms(0);
  for (int k = 0; k < N; ++k) {
    // Step k's inputs: its rows of w = [K k], plus tau_d (theta's last three entries), which
    // acts as the torque inputs do.
    const auto u0 = w.row(kNu * k), u1 = w.row(kNu * k + 1), u2 = w.row(kNu * k + 2),
               u3 = w.row(kNu * k + 3);
    const double* a = lin + kLinFloatsPerStep * k;
    // Rows of z: v 0-2, euler 3-5, w 6-8 (the layout of TableElement::lin).
    for (int i = 0; i < 3; ++i, a += 10) {
      z_next.row(i) = velocity_decay[i] * z.row(i) + a[0] * z.row(3) + a[1] * z.row(4) +
                      a[2] * z.row(5) + a[3] * z.row(6) + a[4] * z.row(7) + a[5] * z.row(8);
      z_next.row(i) += a[6] * u0 + a[7] * u1 + a[8] * u2 + a[9] * u3;
      for (int j = 0; j < 3; ++j) z_next(i, nd0 + 3 + j) += a[7 + j];
      z_next(i, nd0 + i) += force_gain[i];  // f_d
    }
    for (int i = 0; i < 3; ++i, a += 8) {
      // d[roll pitch yaw]+/d yaw = (0, 0, 1).
      if (i < 2)
        z_next.row(3 + i) =
            a[0] * z.row(3) + a[1] * z.row(4) + a[2] * z.row(6) + a[3] * z.row(7) + a[4] * z.row(8);
      else
        z_next.row(3 + i) = a[0] * z.row(3) + a[1] * z.row(4) + z.row(5) + a[2] * z.row(6) +
                            a[3] * z.row(7) + a[4] * z.row(8);
      z_next.row(3 + i) += a[5] * u1 + a[6] * u2 + a[7] * u3;
      for (int j = 0; j < 3; ++j) z_next(3 + i, nd0 + 3 + j) += a[5 + j];
    }
    for (int i = 0; i < 3; ++i, a += 6) {
      z_next.row(6 + i) =
          a[0] * z.row(6) + a[1] * z.row(7) + a[2] * z.row(8) + a[3] * u1 + a[4] * u2 + a[5] * u3;
      for (int j = 0; j < 3; ++j) z_next(6 + i, nd0 + 3 + j) += a[3 + j];
    }
    z.swap(z_next);
    storeEntries(z, k, x_nom, layout, map);
    storeNorms(k + 1);
  }
}

void entryMap(const std::vector<Matrix9, Eigen::aligned_allocator<Matrix9>>& a,
              const std::vector<Matrix9x4, Eigen::aligned_allocator<Matrix9x4>>& b,
              const TableElement::RowMatrix& w, const Eigen::VectorXd& x_nom,
              const Eigen::Vector3d& force_gain, const StateRowLayout& layout,
              TableElement::RowMatrix& map, TableElement::RowMatrix& z,
              TableElement::RowMatrix& z_next) {
  const int N = static_cast<int>(a.size()), nt = static_cast<int>(w.cols()) - 1;
  const int nd0 = thetaDisturbanceOffset(N);
  startRecursion(nt, z);
  map.resize(layout.entries() * N, nt + 1);
  for (int k = 0; k < N; ++k) {
    z_next.noalias() = a[k] * z;
    z_next.noalias() += b[k] * w.middleRows<kNu>(kNu * k);
    z_next.middleCols<3>(nd0 + 3) += b[k].rightCols<3>();  // tau_d acts as the torques do
    for (int i = 0; i < 3; ++i) z_next(kVx - kLinFirst + i, nd0 + i) += force_gain[i];  // f_d
    z.swap(z_next);
    storeEntries(z, k, x_nom, layout, map);
  }
}

Eigen::Vector3d forceGain(const QuadrotorModel& model) {
  Matrix12x6 bd;
  model.disturbanceJacobian(Matrix12x4::Zero(), bd);
  return bd.block<3, 3>(kVx, 0).diagonal();
}

StateRowLayout::StateRowLayout(const MpcProblem& p) : num_state_rows(p.numStateRows()) {
  // Any state will do (the decay is the same at every one): hover at rest.
  Vector12 x = Vector12::Zero(), x_next;
  Matrix12 A;
  Matrix12x4 B;
  p.model().stepJacobians(x, p.uHover(), x_next, A, B, Vector6::Zero());
  velocity_decay = A.block<3, 3>(kVx, kVx).diagonal();
  for (int i = 0; i < 3; ++i)
    velocity_decay_float[i] = static_cast<double>(static_cast<float>(velocity_decay[i]));
  for (const StateRow& row : p.stateRows()) {
    if (row.index < kLinFirst || row.index >= kNx)
      throw std::invalid_argument("state rows on entries below kLinFirst are not supported");
    auto it = std::find(entry_state.begin(), entry_state.end(), row.index);
    if (it == entry_state.end()) {
      entry_state.push_back(row.index);
      it = entry_state.end() - 1;
    }
    row_entry.push_back(static_cast<int>(it - entry_state.begin()));
  }
}

void TableElement::prepareScreening(const MpcProblem& p) {
  const StateRowLayout layout(p);
  const int na = static_cast<int>(L.rows()), n = static_cast<int>(k.size()), nt = thetaSize();
  screen = Screening();
  screen.lnorm.resize(na);
  const int N = horizon();
  for (int i = 0; i < na; ++i) screen.lnorm[i] = bf16Up(roundUp(lawRowNorm(L.row(i).data(), N)));
  std::vector<char> pinned;
  pinnedInputs(*this, layout.num_state_rows, pinned);
  screen.unorm.setZero(n);
  for (int j = 0, row = 0; j < n && row < K.rows(); ++j)
    if (!pinned[j]) screen.unorm[j] = bf16Up(roundUp(lawRowNorm(K.row(row++).data(), N)));
  TableElement::RowMatrix map, z, z_next, w;
  Eigen::VectorXd lin_d, x_nom_d;
  floatEntryMap(*this, layout, forceGain(p.model()), map, z, z_next, w, lin_d, x_nom_d);
  screen.xnorm.resize(map.rows());
  for (int i = 0; i < map.rows(); ++i)
    screen.xnorm[i] = bf16Up(roundUp(map.row(i).head(nt).norm()));
  screen.theta.setZero(nt);
  screen.lam.setZero(na);
  screen.ubar.setZero(n);
  screen.x.setZero(map.rows());
}

bool TableElement::screeningFinite() const {
  for (const VectorBf16* v : {&screen.lnorm, &screen.unorm, &screen.xnorm})
    for (int i = 0; i < v->size(); ++i)
      if (!std::isfinite(fromBf16((*v)[i]))) return false;
  return true;
}

Eigen::VectorXd expandRefs(const Eigen::VectorXd& reduced) {
  const int N = static_cast<int>(reduced.size()) / kRefPerStep;
  Eigen::VectorXd full = Eigen::VectorXd::Zero(kNx * N);
  for (int k = 0; k < N; ++k)
    for (int j = 0; j < kRefPerStep; ++j)
      full[kNx * k + kRefIndex[j]] = reduced[kRefPerStep * k + j];
  return full;
}

Eigen::VectorXd TableElement::nominalRefs() const { return expandRefs(refs); }

std::size_t TableElement::bytes() const {
  auto f = [](const auto& m) { return static_cast<std::size_t>(m.size()) * sizeof(m.data()[0]); };
  return sizeof(*this) + f(refs) + f(U) + (active.capacity() + elastic.capacity()) * sizeof(int) +
         f(K) + f(k) + f(L) + f(l) + f(lin) + f(x_nom) + f(diag_h) + f(newton) + f(dev_l) +
         f(dev_u) + f(dev_x) + f(screen.lnorm) + f(screen.unorm) + f(screen.xnorm) +
         f(screen.theta) + f(screen.lam) + f(screen.ubar) + f(screen.x);
}

}  // namespace npe

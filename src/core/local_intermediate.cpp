#include "npe_control/core/local_intermediate.h"

#include "npe_control/core/condensing.h"
#include "npe_control/core/finite.h"
#include "npe_control/core/local_law.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace npe {

// Rows of the soft QP: the state rows [0, ns) (with -1 in the slack column of a soft row),
// the input rows [ns, ns + 2n) (the local QP's), the slack rows [ns + 2n, ns + 2n + nc)
// (-c_s <= 0 for a slot in use, else 0 <= 1). Variables [Ubar (n) ; c (nc)]. A solve with k
// slack slots takes the first n + k variables and ns + 2n + k rows: the QP of the soft set's
// size, not of the largest.
namespace {
std::vector<int> slackSizes(int nc) {
  std::vector<int> sizes;
  for (int k : {4, 8})
    if (k < nc) sizes.push_back(k);
  sizes.push_back(nc);
  return sizes;
}
}  // namespace

LocalSnapshot::LocalSnapshot(const MpcProblem& p) {
  const int N = p.horizon(), n = p.numInputs(), ns = p.numStateRows();
  const int nc = LocalIntermediate::maxSoft(p);
  slack_sizes = slackSizes(nc);
  for (int k : slack_sizes) solvers.emplace_back(n + k, ns + 2 * n + k, p.settings().qp);
  refs.setZero(kRefPerStep * N);
  U.setZero(n);
  Hx.setZero(n, kNx);
  Hr.setZero(n, kRefPerStep * N);
  Hd.setZero(n, kNd);
  h0.setZero(n);
  G.setZero(ns + nc + 2 * n, n + nc);
  gamma0.setZero(ns + nc + 2 * n);
  Gx.setZero(ns, kNx);
  Gd.setZero(ns, kNd);
  hessian_.setZero(n + nc, n + nc);
}

bool LocalSnapshot::fill(const LocalQp& q, const Vector12& x0_star, const Eigen::VectorXd& refs12,
                         const Vector6& d_star, const Eigen::VectorXd& U_star,
                         const NlpSettings& nlp) {
  valid = false;
  const int n = static_cast<int>(U.size()), N = n / kNu, ns = static_cast<int>(Gx.rows());
  const int nc = static_cast<int>(G.cols()) - n;
  if (q.H.rows() != n || q.numRows() != ns + 2 * n || U_star.size() != n ||
      refs12.size() != kNx * N)
    return false;
  x0 = x0_star;
  d = d_star;
  U = U_star;
  for (int k = 0; k < N; ++k)
    for (int j = 0; j < kRefPerStep; ++j) {
      refs[kRefPerStep * k + j] = refs12[kNx * k + kRefIndex[j]];
      Hr.col(kRefPerStep * k + j) = q.Hr.col(kNx * k + kRefIndex[j]);
    }
  Hx = q.Hx;
  Hd = q.Hd;
  h0 = q.h0;
  G.setZero();
  G.topLeftCorner(ns + 2 * n, n) = q.Gamma;
  gamma0.head(ns + 2 * n) = q.gamma0;
  gamma0.tail(nc).setOnes();
  Gx = q.Gx0.topRows(ns);
  Gd = q.Gd0.topRows(ns);
  hessian_.setZero();
  hessian_.topLeftCorner(n, n) = q.H;
  hessian_.diagonal().tail(nc).setConstant(nlp.elastic_quadratic);
  if (!allFiniteFast(hessian_) || !allFiniteFast(G) || !allFiniteFast(gamma0) ||
      !allFiniteFast(Hx) || !allFiniteFast(Hr) || !allFiniteFast(Hd) || !allFiniteFast(Gx) ||
      !allFiniteFast(Gd) || !h0.allFinite() || !x0.allFinite() || !refs.allFinite() ||
      !d.allFinite() || !U.allFinite())
    return false;
  valid = true;
  for (std::size_t i = 0; i < solvers.size(); ++i) {
    const int k = n + slack_sizes[i];
    valid = valid && solvers[i].factorize(hessian_.topLeftCorner(k, k));
  }
  return valid;
}

LocalIntermediate::LocalIntermediate(const MpcProblem& problem)
    : problem_(problem),
      snapshot_(std::make_unique<LocalSnapshot>(problem)),
      n_(problem.numInputs()),
      ns_(problem.numStateRows()),
      nc_(maxSoft(problem)) {
  theta_.setZero(thetaSize(problem.horizon()));
  hz_.setZero(n_ + nc_);
  gz_.setZero(ns_ + nc_ + 2 * n_);
  planned_ = problem.UHover();
  xs_.resize(problem.horizon() + 1);
  g_.setZero(ns_);
  soft_.reserve(nc_);
  slot_.assign(ns_, -1);
  warm_.reserve(n_ + nc_);
}

double LocalIntermediate::objective(const Vector12& x0,
                                    const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                    const Eigen::Ref<const Eigen::VectorXd>& U) {
  rolloutStates(problem_.model(), x0, U, xs_, d);
  problem_.stateConstraints(xs_, g_);
  const double j = problem_.cost(xs_, refs, U, d) + problem_.elasticPenalty(g_);
  return std::isfinite(j) ? j : std::numeric_limits<double>::infinity();
}

void LocalIntermediate::swap(std::unique_ptr<LocalSnapshot>& other) {
  std::swap(snapshot_, other);
  // Row i means the same bound of the same step in every element's local QP: the last
  // active set stays the warm start (the slack rows' slots are refilled below).
  soft_.clear();
  std::fill(slot_.begin(), slot_.end(), -1);
}

bool LocalIntermediate::compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                                const Vector6& d, Vector4& u) {
  info_ = LocalIntermediateInfo();
  if (!ready()) return false;
  LocalSnapshot& s = *snapshot_;
  const int N = problem_.horizon(), nd0 = thetaDisturbanceOffset(N);
  const NlpSettings& nlp = problem_.settings().nlp;
  computeTheta(x0, refs, d, s.x0, s.refs, s.d, theta_);
  if (!theta_.allFinite()) return false;
  // h(theta) = h0 + Hx xbar0 + Hr rbar + Hd dbar, gamma(theta) = gamma0 + Gx xbar0 + Gd dbar
  // (doc/formulation.md "Local QP").
  hz_.head(n_) = s.h0;
  hz_.head(n_).noalias() += s.Hx * theta_.head<kNx>();
  hz_.head(n_).noalias() += s.Hr * theta_.segment(kNx, kRefPerStep * N);
  hz_.head(n_).noalias() += s.Hd * theta_.segment<kNd>(nd0);
  hz_.tail(nc_).setConstant(nlp.elastic_linear);
  gz_ = s.gamma0;
  gz_.head(ns_).noalias() += s.Gx * theta_.head<kNx>();
  gz_.head(ns_).noalias() += s.Gd * theta_.segment<kNd>(nd0);
  // The soft set starts from the rows violated at Ubar = 0 (the last solve's slack columns
  // cleared first).
  const int rows0 = ns_ + 2 * n_;  // the first slack row
  for (int i : soft_) {
    s.G(i, n_ + slot_[i]) = 0.0;
    s.G(rows0 + slot_[i], n_ + slot_[i]) = 0.0;
    gz_[rows0 + slot_[i]] = 1.0;
    slot_[i] = -1;
  }
  soft_.clear();
  auto soften = [&](int i) {
    if (static_cast<int>(soft_.size()) == nc_) return false;
    const int c = static_cast<int>(soft_.size());
    slot_[i] = c;
    soft_.push_back(i);  // within the reserved capacity
    s.G(i, n_ + c) = -1.0;
    s.G(rows0 + c, n_ + c) = -1.0;
    gz_[rows0 + c] = 0.0;
    return true;
  };
  for (int i = 0; i < ns_; ++i)
    if (gz_[i] < 0.0 && !soften(i)) return false;
  QpSolver* solver = nullptr;
  for (int round = 0; round <= nc_; ++round) {
    ++info_.rounds;
    // The smallest QP with a slot for every soft row.
    std::size_t size = 0;
    while (s.slack_sizes[size] < static_cast<int>(soft_.size())) ++size;
    const int k = s.slack_sizes[size];
    solver = &s.solvers[size];
    if (solver->solveFactorized(hz_.head(n_ + k), s.G.topLeftCorner(rows0 + k, n_ + k),
                                gz_.head(rows0 + k), &warm_) != QpStatus::kOptimal)
      return false;
    const auto lam = solver->multipliers();
    bool grown = false;
    for (int i = 0; i < ns_; ++i)
      if (slot_[i] < 0 && lam[i] > nlp.elastic_linear) {
        if (!soften(i)) return false;
        grown = true;
      }
    warm_ = solver->activeSet();  // capacity n + nc reserved: no allocation
    if (!grown) break;
    if (round == nc_) return false;
  }
  const Eigen::VectorXd& z = solver->solution();
  planned_ = s.U + z.head(n_);
  planned_ = planned_.cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
  if (!planned_.allFinite()) return false;
  u = planned_.head<kNu>();
  info_.solved = true;
  info_.soft_rows = static_cast<int>(soft_.size());
  for (int c = 0; c < info_.soft_rows; ++c) info_.slack_max = std::max(info_.slack_max, z[n_ + c]);
  return true;
}

}  // namespace npe

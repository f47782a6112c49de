// Google Benchmark cases of the QP solver on a local-QP-sized problem: a condensed MPC of
// four coupled double integrators (4 inputs, horizon 10: 40 variables; 200 one-sided rows:
// velocity boxes, position upper bounds, input boxes), a few rows active. main() is in
// another file of npe_microbench.
//
// BM_QpCold: cold solve() including the Cholesky and L^-T. BM_QpWarm: a controller tick:
// the Hessian is constant and factorised once (factorize()), each iteration has a
// slightly different initial state (h and g change) and is solved with solveFactorized()
// warm-started from the previous active set. BM_QpWarmRefactor: the same through solve(),
// i.e. with the Cholesky and L^-T redone every tick (a Hessian that changes).
// BM_QpTestset/<file>: cold solve() of files of the outside test set (when
// NPE_QP_TESTSET_DIR is defined at compile time).
#include "npe_control/core/qp_file.h"
#include "npe_control/core/qp_solver.h"

#include <benchmark/benchmark.h>

#include <Eigen/Dense>

#include <random>
#include <string>
#include <vector>

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// The QP of one tick as an affine function of the initial state: h = Fh x0 + h0,
// g = g0 + Fg x0.
struct MpcQp {
  MatrixXd H, G, Fh, Fg;
  VectorXd h0, g0;
  VectorXd x0_nominal;

  void at(const VectorXd& x0, VectorXd& h, VectorXd& g) const {
    h = Fh * x0 + h0;
    g = g0 + Fg * x0;
  }
};

MpcQp buildMpcQp() {
  constexpr int kAxes = 4;         // inputs
  constexpr int kNx = 2 * kAxes;   // positions then velocities
  constexpr int kN = 10;           // horizon
  constexpr double kDt = 0.1;      // [s]
  constexpr double kSpring = 2.0;  // coupling between neighbours of the chain [1/s^2]
  constexpr double kVmax = 1.0;    // [m/s]
  constexpr double kPmax = 1.5;    // [m]
  constexpr double kUmax = 2.0;    // [m/s^2]
  // Continuous chain: p'' = u + k (p_{i-1} - 2 p_i + p_{i+1}); explicit-Euler on v, then
  // p with the new v (symplectic), which keeps the chain stable.
  MatrixXd K = MatrixXd::Zero(kAxes, kAxes);
  for (int i = 0; i < kAxes; ++i) {
    K(i, i) = -2.0 * kSpring;
    if (i > 0) K(i, i - 1) = kSpring;
    if (i + 1 < kAxes) K(i, i + 1) = kSpring;
  }
  const MatrixXd I = MatrixXd::Identity(kAxes, kAxes);
  MatrixXd A(kNx, kNx), B(kNx, kAxes);
  A << I + kDt * kDt * K, kDt * I, kDt * K, I;
  B << kDt * kDt * I, kDt * I;

  // X = AA x0 + BB U with X = [x1 .. xN].
  MatrixXd AA(kNx * kN, kNx), BB = MatrixXd::Zero(kNx * kN, kAxes * kN);
  MatrixXd Ak = A;
  for (int k = 0; k < kN; ++k) {
    AA.middleRows(kNx * k, kNx) = Ak;
    Ak = A * Ak;
  }
  for (int k = 0; k < kN; ++k) {
    MatrixXd M = B;
    for (int j = k; j >= 0; --j) {
      BB.block(kNx * k, kAxes * j, kNx, kAxes) = M;
      M = A * M;
    }
  }
  // Cost: sum |x_k - r|_Q^2 + |u_k|_R^2 with r = (0.5 m on every position, 0 velocity).
  VectorXd q(kNx);
  q << VectorXd::Constant(kAxes, 10.0), VectorXd::Constant(kAxes, 1.0);
  const VectorXd QQ = q.replicate(kN, 1);
  VectorXd ref = VectorXd::Zero(kNx * kN);
  for (int k = 0; k < kN; ++k) ref.segment(kNx * k, kAxes).setConstant(0.5);
  const double r = 0.05;

  MpcQp qp;
  const MatrixXd QBB = QQ.asDiagonal() * BB;
  qp.H = BB.transpose() * QBB;
  qp.H.diagonal().array() += r;
  qp.H = (0.5 * (qp.H + qp.H.transpose())).eval();
  qp.Fh = QBB.transpose() * AA;
  qp.h0 = -QBB.transpose() * ref;

  // Rows: v <= vmax, -v <= vmax, p <= pmax at every step (120), then input boxes (80).
  const int rows_state = 3 * kAxes * kN;
  const int m = rows_state + 2 * kAxes * kN;
  qp.G.setZero(m, kAxes * kN);
  qp.Fg.setZero(m, kNx);
  qp.g0.setZero(m);
  int row = 0;
  for (int k = 0; k < kN; ++k) {
    for (int a = 0; a < kAxes; ++a) {
      const int iv = kNx * k + kAxes + a;
      const int ip = kNx * k + a;
      qp.G.row(row) = BB.row(iv);
      qp.Fg.row(row) = -AA.row(iv);
      qp.g0[row++] = kVmax;
      qp.G.row(row) = -BB.row(iv);
      qp.Fg.row(row) = AA.row(iv);
      qp.g0[row++] = kVmax;
      qp.G.row(row) = BB.row(ip);
      qp.Fg.row(row) = -AA.row(ip);
      qp.g0[row++] = kPmax;
    }
  }
  qp.G.middleRows(row, kAxes * kN).setIdentity();
  qp.g0.segment(row, kAxes * kN).setConstant(kUmax);
  row += kAxes * kN;
  qp.G.middleRows(row, kAxes * kN) = -MatrixXd::Identity(kAxes * kN, kAxes * kN);
  qp.g0.segment(row, kAxes * kN).setConstant(kUmax);
  // Start at rest away from the reference, first mass moving: the velocity bounds and the
  // first inputs saturate.
  qp.x0_nominal = VectorXd::Zero(kNx);
  qp.x0_nominal << 0.0, 0.3, 0.2, 0.4, 0.95, -0.6, 0.3, 0.0;
  return qp;
}

const MpcQp& mpcQp() {
  static const MpcQp qp = buildMpcQp();
  return qp;
}

// Initial states of consecutive ticks: the nominal one plus a small random walk.
std::vector<std::pair<VectorXd, VectorXd>> tickSequence(int count) {
  const MpcQp& qp = mpcQp();
  std::mt19937 rng(42);
  std::normal_distribution<double> N(0.0, 0.01);
  std::vector<std::pair<VectorXd, VectorXd>> ticks;
  VectorXd x0 = qp.x0_nominal;
  for (int t = 0; t < count; ++t) {
    for (int i = 0; i < x0.size(); ++i) x0[i] = qp.x0_nominal[i] + N(rng);
    VectorXd h, g;
    qp.at(x0, h, g);
    ticks.emplace_back(h, g);
  }
  return ticks;
}

void BM_QpCold(benchmark::State& state) {
  const MpcQp& qp = mpcQp();
  VectorXd h, g;
  qp.at(qp.x0_nominal, h, g);
  npe::QpSolver solver(static_cast<int>(qp.H.rows()), static_cast<int>(qp.G.rows()));
  npe::QpStatus status = npe::QpStatus::kOptimal;
  for (auto _ : state) {
    status = solver.solve(qp.H, h, qp.G, g);
    benchmark::DoNotOptimize(solver.solution().data());
  }
  if (status != npe::QpStatus::kOptimal) state.SkipWithError("QP not optimal");
  state.counters["active"] = static_cast<double>(solver.activeSet().size());
  state.counters["iterations"] = solver.info().iterations;
  state.counters["rows"] = static_cast<double>(qp.G.rows());
}
BENCHMARK(BM_QpCold);

template <bool kFactorized>
void qpWarm(benchmark::State& state) {
  const MpcQp& qp = mpcQp();
  const auto ticks = tickSequence(64);
  npe::QpSolver solver(static_cast<int>(qp.H.rows()), static_cast<int>(qp.G.rows()));
  solver.factorize(qp.H);
  std::vector<int> warm;
  warm.reserve(qp.H.rows());
  solver.solve(qp.H, ticks[0].first, qp.G, ticks[0].second);
  warm.assign(solver.activeSet().begin(), solver.activeSet().end());
  std::size_t t = 0;
  long iterations = 0, solves = 0, failures = 0;
  for (auto _ : state) {
    t = (t + 1) % ticks.size();
    const auto& tick = ticks[t];
    const npe::QpStatus status = kFactorized
                                     ? solver.solveFactorized(tick.first, qp.G, tick.second, &warm)
                                     : solver.solve(qp.H, tick.first, qp.G, tick.second, &warm);
    if (status != npe::QpStatus::kOptimal) ++failures;
    warm.assign(solver.activeSet().begin(), solver.activeSet().end());
    iterations += solver.info().iterations;
    ++solves;
    benchmark::DoNotOptimize(solver.solution().data());
  }
  if (failures > 0) state.SkipWithError("QP not optimal");
  state.counters["active"] = static_cast<double>(solver.activeSet().size());
  state.counters["iterations"] = solves > 0 ? static_cast<double>(iterations) / solves : 0.0;
}

void BM_QpWarm(benchmark::State& state) { qpWarm<true>(state); }
void BM_QpWarmRefactor(benchmark::State& state) { qpWarm<false>(state); }
BENCHMARK(BM_QpWarm);
BENCHMARK(BM_QpWarmRefactor);

#ifdef NPE_QP_TESTSET_DIR
void BM_QpTestset(benchmark::State& state, const std::string& name) {
  npe::QpProblem p;
  try {
    p = npe::readQpFile(std::string(NPE_QP_TESTSET_DIR) + "/" + name + ".qp");
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
    return;
  }
  npe::QpSolver solver(p.n, p.m);
  npe::QpStatus status = npe::QpStatus::kOptimal;
  for (auto _ : state) {
    status = solver.solve(p.P, p.q, p.G, p.h);
    benchmark::DoNotOptimize(solver.solution().data());
  }
  if (status != npe::QpStatus::kOptimal) state.SkipWithError("QP not optimal");
  state.counters["active"] = static_cast<double>(solver.activeSet().size());
}
BENCHMARK_CAPTURE(BM_QpTestset, LIPMWALK0, std::string("LIPMWALK0"));
BENCHMARK_CAPTURE(BM_QpTestset, WHLIPBAL0, std::string("WHLIPBAL0"));
BENCHMARK_CAPTURE(BM_QpTestset, WHLIPBAL10, std::string("WHLIPBAL10"));
#endif

}  // namespace

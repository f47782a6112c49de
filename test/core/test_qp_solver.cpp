// QpSolver against ground truth: KKT conditions computed here from the data, brute-force
// enumeration of active sets on small problems, known solutions of degenerate problems and
// the outside test set (test/data/qp_testset). Also: status codes on bad input and no heap
// allocation inside solve().
#include "npe_control/core/qp_file.h"
#include "npe_control/core/qp_solver.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <dirent.h>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <new>
#include <random>
#include <string>
#include <vector>

#include "../common/alloc_counter.h"

namespace npe {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

struct Problem {
  MatrixXd H;
  VectorXd h;
  MatrixXd G;
  VectorXd g;
  VectorXd z_star;  // known solution, when known
};

struct Kkt {
  double stationarity, primal, dual, complementarity;
  double max() const { return std::max({stationarity, primal, dual, complementarity}); }
};

// KKT residuals from the data and the returned z, lambda only (never from QpInfo).
Kkt kktResiduals(const MatrixXd& H, const VectorXd& h, const MatrixXd& G, const VectorXd& g,
                 const VectorXd& z, const VectorXd& lambda) {
  Kkt k{};
  k.stationarity = (H * z + h + G.transpose() * lambda).lpNorm<Eigen::Infinity>();
  if (G.rows() > 0) {
    const VectorXd slack = g - G * z;
    k.primal = std::max(0.0, -slack.minCoeff());
    k.dual = std::max(0.0, -lambda.minCoeff());
    k.complementarity = lambda.cwiseProduct(slack).cwiseAbs().maxCoeff();
  }
  return k;
}

double objective(const Problem& p, const VectorXd& z) { return 0.5 * z.dot(p.H * z) + p.h.dot(z); }

MatrixXd randomSpd(std::mt19937& rng, int n, double shift) {
  std::normal_distribution<double> N(0.0, 1.0);
  MatrixXd A(n, n);
  for (int i = 0; i < A.size(); ++i) A.data()[i] = N(rng);
  MatrixXd H = A * A.transpose() / n;
  H.diagonal().array() += shift;
  return 0.5 * (H + H.transpose());
}

// Strictly convex, feasible by construction, with a known solution z* and k active rows:
// g = G z* on the active rows, + slack elsewhere; h makes (z*, lambda*) satisfy KKT.
Problem randomProblem(std::mt19937& rng, int n, int m, int k) {
  std::normal_distribution<double> N(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Problem p;
  p.H = randomSpd(rng, n, 0.1);
  p.G.resize(m, n);
  for (int i = 0; i < p.G.size(); ++i) p.G.data()[i] = N(rng);
  p.z_star.resize(n);
  for (int i = 0; i < n; ++i) p.z_star[i] = N(rng);
  std::vector<int> rows(m);
  for (int i = 0; i < m; ++i) rows[i] = i;
  std::shuffle(rows.begin(), rows.end(), rng);
  VectorXd lambda = VectorXd::Zero(m);
  p.g = p.G * p.z_star;
  for (int r = 0; r < m; ++r) {
    const int i = rows[r];
    if (r < k) {
      lambda[i] = 0.1 + 2.0 * U(rng);
    } else {
      p.g[i] += 0.01 + U(rng);
    }
  }
  p.h = -p.H * p.z_star - p.G.transpose() * lambda;
  return p;
}

// Brute force: for every subset S of rows with |S| <= n and independent rows, solve the
// equality-constrained KKT system and keep the feasible one with lambda >= 0.
bool bruteForce(const Problem& p, VectorXd& z_best) {
  const int n = static_cast<int>(p.H.rows());
  const int m = static_cast<int>(p.G.rows());
  for (unsigned mask = 0; mask < (1u << m); ++mask) {
    std::vector<int> S;
    for (int i = 0; i < m; ++i) {
      if (mask & (1u << i)) S.push_back(i);
    }
    const int k = static_cast<int>(S.size());
    if (k > n) continue;
    MatrixXd GS(k, n);
    VectorXd gS(k);
    for (int j = 0; j < k; ++j) {
      GS.row(j) = p.G.row(S[j]);
      gS[j] = p.g[S[j]];
    }
    if (k > 0 && Eigen::FullPivLU<MatrixXd>(GS).rank() < k) continue;
    MatrixXd K = MatrixXd::Zero(n + k, n + k);
    K.topLeftCorner(n, n) = p.H;
    K.topRightCorner(n, k) = GS.transpose();
    K.bottomLeftCorner(k, n) = GS;
    VectorXd rhs(n + k);
    rhs << -p.h, gS;
    const VectorXd sol = K.fullPivLu().solve(rhs);
    const VectorXd z = sol.head(n);
    if (k > 0 && sol.tail(k).minCoeff() < -1e-10) continue;
    if (m > 0 && (p.G * z - p.g).maxCoeff() > 1e-10) continue;
    z_best = z;
    return true;
  }
  return false;
}

void expectOptimal(QpSolver& solver, const Problem& p, double tol, const std::string& what) {
  const VectorXd lambda = solver.multipliers();
  ASSERT_EQ(lambda.size(), p.G.rows()) << what;
  const Kkt k = kktResiduals(p.H, p.h, p.G, p.g, solver.solution(), lambda);
  EXPECT_LT(k.stationarity, tol) << what;
  EXPECT_LT(k.primal, tol) << what;
  EXPECT_LT(k.dual, tol) << what;
  EXPECT_LT(k.complementarity, tol) << what;
  // The solver's own report: its multipliers before the clip at 0 were dual feasible too.
  EXPECT_GE(solver.info().dual, 0.0) << what;
  EXPECT_LT(solver.info().dual, tol) << what;
  // Multipliers are zero off the active set.
  std::vector<char> in_set(p.G.rows(), 0);
  for (int i : solver.activeSet()) {
    ASSERT_GE(i, 0);
    ASSERT_LT(i, p.G.rows());
    in_set[i] = 1;
  }
  for (int i = 0; i < p.G.rows(); ++i) {
    if (!in_set[i]) {
      EXPECT_EQ(lambda[i], 0.0) << what << " row " << i;
    }
  }
}

TEST(QpSolver, RandomMpcSizedProblemsSatisfyKkt) {
  std::mt19937 rng(12345);
  QpSolver solver(40, 200);
  for (int seed = 0; seed < 60; ++seed) {
    const int k = 2 + seed % 15;
    const Problem p = randomProblem(rng, 40, 200, k);
    const QpStatus st = solver.solve(p.H, p.h, p.G, p.g);
    ASSERT_EQ(st, QpStatus::kOptimal) << "seed " << seed;
    expectOptimal(solver, p, 1e-8, "seed " + std::to_string(seed));
    EXPECT_LT((solver.solution() - p.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << seed;
    EXPECT_EQ(static_cast<int>(solver.activeSet().size()), k) << seed;
    EXPECT_NEAR(solver.info().objective, objective(p, solver.solution()),
                1e-9 * (1.0 + std::abs(solver.info().objective)));
  }
}

TEST(QpSolver, SmallProblemsMatchBruteForceEnumeration) {
  std::mt19937 rng(777);
  std::normal_distribution<double> N(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  int checked = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int n = 2 + trial % 4;
    const int m = 1 + (trial / 4) % 8;
    Problem p;
    p.H = randomSpd(rng, n, 0.05);
    p.h.resize(n);
    for (int i = 0; i < n; ++i) p.h[i] = 3.0 * N(rng);
    p.G.resize(m, n);
    for (int i = 0; i < p.G.size(); ++i) p.G.data()[i] = N(rng);
    VectorXd z0(n);
    for (int i = 0; i < n; ++i) z0[i] = N(rng);
    p.g = p.G * z0;
    for (int i = 0; i < m; ++i) p.g[i] += 0.5 * U(rng);  // z0 is feasible
    VectorXd z_bf;
    ASSERT_TRUE(bruteForce(p, z_bf)) << trial;
    QpSolver solver(n, m);
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g), QpStatus::kOptimal) << trial;
    EXPECT_LT((solver.solution() - z_bf).lpNorm<Eigen::Infinity>(), 1e-8) << trial;
    EXPECT_NEAR(objective(p, solver.solution()), objective(p, z_bf),
                1e-9 * (1.0 + std::abs(objective(p, z_bf))))
        << trial;
    expectOptimal(solver, p, 1e-9, "trial " + std::to_string(trial));
    ++checked;
  }
  EXPECT_EQ(checked, 400);
}

TEST(QpSolver, WarmStartFromOptimalSetTakesAtMostOneIteration) {
  std::mt19937 rng(99);
  QpSolver solver(40, 200);
  for (int seed = 0; seed < 20; ++seed) {
    const Problem p = randomProblem(rng, 40, 200, 3 + seed % 10);
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g), QpStatus::kOptimal);
    const VectorXd z_cold = solver.solution();
    const std::vector<int> active = solver.activeSet();
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g, &active), QpStatus::kOptimal);
    EXPECT_LE(solver.info().iterations, 1) << seed;
    EXPECT_LT((solver.solution() - z_cold).lpNorm<Eigen::Infinity>(), 1e-9) << seed;
    expectOptimal(solver, p, 1e-8, "warm " + std::to_string(seed));

    // A wrong warm set (some optimal rows, some inactive rows, junk indices) still ends
    // at the optimum.
    std::vector<int> wrong = active;
    wrong.resize(wrong.size() / 2);
    for (int i = 0; i < 8; ++i) wrong.push_back((seed * 37 + i * 11) % 200);
    wrong.push_back(-3);
    wrong.push_back(100000);
    wrong.push_back(wrong.front());
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g, &wrong), QpStatus::kOptimal);
    EXPECT_LT((solver.solution() - z_cold).lpNorm<Eigen::Infinity>(), 1e-8) << seed;
    expectOptimal(solver, p, 1e-8, "wrong warm " + std::to_string(seed));
  }
}

// J is kept in product form (Householder vectors on L^-T) while few rows are active and
// formed explicitly for a drop or once more than n/3 rows are active; warm rows whose
// multiplier is negative are removed by re-adding the rows after them. Active sets from
// 1 to n rows cross every one of these paths, cold, warm and factorised.
TEST(QpSolver, ProductFormAndExplicitJAgree) {
  std::mt19937 rng(2024);
  constexpr int kN = 18;
  constexpr int kM = 60;
  QpSolver solver(kN, kM);
  QpSolver factorized(kN, kM);
  for (int k = 1; k <= kN; ++k) {
    const Problem p = randomProblem(rng, kN, kM, k);
    const std::string what = "k = " + std::to_string(k);
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g), QpStatus::kOptimal) << what;
    expectOptimal(solver, p, 1e-8, "cold " + what);
    EXPECT_LT((solver.solution() - p.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << what;
    const std::vector<int> active = solver.activeSet();
    EXPECT_EQ(static_cast<int>(active.size()), k) << what;

    // Optimal set reversed: still 0 iterations.
    const std::vector<int> reversed(active.rbegin(), active.rend());
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g, &reversed), QpStatus::kOptimal) << what;
    EXPECT_EQ(solver.info().iterations, 0) << what;
    expectOptimal(solver, p, 1e-8, "warm " + what);

    // Inactive rows interleaved with the optimal ones: some come out with a negative
    // multiplier and are dropped from the middle of the warm set.
    std::vector<int> mixed;
    for (int j = 0; j < k; ++j) {
      mixed.push_back(active[j]);
      for (int i = 0; i < kM; ++i) {
        if (std::find(active.begin(), active.end(), (i + 7 * j) % kM) == active.end()) {
          mixed.push_back((i + 7 * j) % kM);
          break;
        }
      }
    }
    ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g, &mixed), QpStatus::kOptimal) << what;
    expectOptimal(solver, p, 1e-8, "mixed warm " + what);
    EXPECT_LT((solver.solution() - p.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << what;

    ASSERT_TRUE(factorized.factorize(p.H));
    ASSERT_EQ(factorized.solveFactorized(p.h, p.G, p.g, &mixed), QpStatus::kOptimal) << what;
    expectOptimal(factorized, p, 1e-8, "factorized mixed warm " + what);
    ASSERT_EQ(factorized.solveFactorized(p.h, p.G, p.g, &active), QpStatus::kOptimal) << what;
    EXPECT_EQ(factorized.info().iterations, 0) << what;
    EXPECT_LT((factorized.solution() - p.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << what;
  }
}

TEST(QpSolver, ReportsInfeasibleNotConvexNumericalErrorAndInvalidInput) {
  QpSolver solver(2, 4);
  const MatrixXd H = MatrixXd::Identity(2, 2);
  const VectorXd h = VectorXd::Zero(2);
  MatrixXd G(2, 2);
  G << 1, 0, -1, 0;  // z1 <= -1 and -z1 <= -1
  VectorXd g(2);
  g << -1, -1;
  EXPECT_EQ(solver.solve(H, h, G, g), QpStatus::kInfeasible);
  EXPECT_EQ(solver.info().status, QpStatus::kInfeasible);

  // Infeasible through a combination of rows: z1 + z2 <= -1, z1 >= 0, z2 >= 0.
  MatrixXd G3(3, 2);
  G3 << 1, 1, -1, 0, 0, -1;
  VectorXd g3(3);
  g3 << -1, 0, 0;
  EXPECT_EQ(solver.solve(H, h, G3, g3), QpStatus::kInfeasible);
  // A zero row with a negative bound.
  MatrixXd Gz = MatrixXd::Zero(1, 2);
  VectorXd gz = VectorXd::Constant(1, -1.0);
  EXPECT_EQ(solver.solve(H, h, Gz, gz), QpStatus::kInfeasible);

  MatrixXd Hbad(2, 2);
  Hbad << 1, 0, 0, -1;
  EXPECT_EQ(solver.solve(Hbad, h, G, -g), QpStatus::kNotConvex);
  Hbad << 1, 0, 0, 0;  // singular
  EXPECT_EQ(solver.solve(Hbad, h, G, -g), QpStatus::kNotConvex);
  EXPECT_FALSE(solver.factorize(Hbad));

  const double nan = std::numeric_limits<double>::quiet_NaN();
  MatrixXd Hn = H;
  Hn(0, 1) = nan;
  EXPECT_EQ(solver.solve(Hn, h, G, -g), QpStatus::kNumericalError);
  VectorXd hn = h;
  hn[1] = nan;
  EXPECT_EQ(solver.solve(H, hn, G, -g), QpStatus::kNumericalError);
  MatrixXd Gn = G;
  Gn(1, 1) = nan;
  EXPECT_EQ(solver.solve(H, h, Gn, -g), QpStatus::kNumericalError);
  VectorXd gn = -g;
  gn[0] = std::numeric_limits<double>::infinity() * -1.0;
  EXPECT_EQ(solver.solve(H, h, G, gn), QpStatus::kNumericalError);
  gn[0] = nan;
  const std::vector<int> warm{0, 1};
  EXPECT_EQ(solver.solve(H, h, G, gn, &warm), QpStatus::kNumericalError);

  EXPECT_EQ(solver.solve(MatrixXd::Identity(3, 3), h, G, g), QpStatus::kInvalidInput);
  EXPECT_EQ(solver.solve(H, VectorXd::Zero(3), G, g), QpStatus::kInvalidInput);
  EXPECT_EQ(solver.solve(H, h, MatrixXd::Zero(2, 3), g), QpStatus::kInvalidInput);
  EXPECT_EQ(solver.solve(H, h, G, VectorXd::Zero(3)), QpStatus::kInvalidInput);
  EXPECT_EQ(solver.solve(H, h, MatrixXd::Zero(5, 2), VectorXd::Zero(5)),
            QpStatus::kInvalidInput);  // more rows than the solver was sized for
  QpSolver fresh(2, 4);
  EXPECT_EQ(fresh.solveFactorized(h, G, g), QpStatus::kInvalidInput);  // no factorize()
  EXPECT_STREQ(toString(QpStatus::kInfeasible), "infeasible");

  // The solver is still fine afterwards, and m = 0 works.
  VectorXd h1(2);
  h1 << -1, 2;
  EXPECT_EQ(solver.solve(H, h1, MatrixXd::Zero(0, 2), VectorXd::Zero(0)), QpStatus::kOptimal);
  EXPECT_NEAR(solver.solution()[0], 1.0, 1e-14);
  EXPECT_NEAR(solver.solution()[1], -2.0, 1e-14);
  EXPECT_EQ(solver.multipliers().size(), 0);
}

TEST(QpSolver, IterationLimitIsReported) {
  std::mt19937 rng(5);
  const Problem p = randomProblem(rng, 20, 60, 8);
  QpSettings settings;
  settings.max_iterations = 3;
  QpSolver solver(20, 60, settings);
  EXPECT_EQ(solver.solve(p.H, p.h, p.G, p.g), QpStatus::kMaxIterations);
  EXPECT_LE(solver.info().iterations, 3);
}

TEST(QpSolver, DegenerateRowsAreHandled) {
  // min |z - (2, 2)|^2 with z1 <= 1 (three copies, one scaled), z2 <= 1, z1 + z2 <= 2
  // (active and dependent on the others), a redundant z1 <= 5 and a zero row 0 <= 0.
  // Solution (1, 1).
  Problem p;
  p.H = 2.0 * MatrixXd::Identity(2, 2);
  p.h = VectorXd::Constant(2, -4.0);
  p.G.resize(7, 2);
  p.G << 1, 0, 1, 0, 0, 1, 1, 1, 2, 0, 1, 0, 0, 0;
  p.g.resize(7);
  p.g << 1, 1, 1, 2, 2, 5, 0;
  QpSolver solver(2, 7);
  ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g), QpStatus::kOptimal);
  EXPECT_NEAR(solver.solution()[0], 1.0, 1e-12);
  EXPECT_NEAR(solver.solution()[1], 1.0, 1e-12);
  expectOptimal(solver, p, 1e-12, "small degenerate");
  // Warm start with all the dependent rows listed.
  const std::vector<int> warm{3, 0, 1, 4, 2, 6};
  ASSERT_EQ(solver.solve(p.H, p.h, p.G, p.g, &warm), QpStatus::kOptimal);
  EXPECT_NEAR(solver.solution()[0], 1.0, 1e-12);
  EXPECT_NEAR(solver.solution()[1], 1.0, 1e-12);
  expectOptimal(solver, p, 1e-12, "small degenerate warm");

  // Random MPC-sized problems with duplicates and combinations of active rows appended,
  // and redundant (looser) copies of rows: the solution does not change.
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> U(0.2, 1.0);
  for (int seed = 0; seed < 20; ++seed) {
    Problem base = randomProblem(rng, 30, 100, 4 + seed % 8);
    QpSolver s0(30, 100);
    ASSERT_EQ(s0.solve(base.H, base.h, base.G, base.g), QpStatus::kOptimal);
    const std::vector<int> act = s0.activeSet();
    const int extra = 3 * static_cast<int>(act.size()) + 5;
    Problem p2 = base;
    p2.G.conservativeResize(100 + extra, Eigen::NoChange);
    p2.g.conservativeResize(100 + extra);
    int r = 100;
    for (std::size_t a = 0; a < act.size(); ++a) {
      const int i = act[a];
      const int j = act[(a + 1) % act.size()];
      p2.G.row(r) = base.G.row(i);  // exact duplicate
      p2.g[r++] = base.g[i];
      const double c1 = U(rng), c2 = U(rng);
      p2.G.row(r) = c1 * base.G.row(i) + c2 * base.G.row(j);  // dependent, active
      p2.g[r++] = c1 * base.g[i] + c2 * base.g[j];
      p2.G.row(r) = 3.0 * base.G.row(i);  // scaled duplicate
      p2.g[r++] = 3.0 * base.g[i];
    }
    for (int e = 0; e < 5; ++e) {
      p2.G.row(r) = base.G.row(e);  // looser copy: redundant
      p2.g[r++] = base.g[e] + 1.0;
    }
    ASSERT_EQ(r, 100 + extra);
    QpSolver s2(30, 100 + extra);
    ASSERT_EQ(s2.solve(p2.H, p2.h, p2.G, p2.g), QpStatus::kOptimal) << seed;
    EXPECT_LT((s2.solution() - base.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << seed;
    expectOptimal(s2, p2, 1e-8, "degenerate " + std::to_string(seed));
    // Warm start that lists every dependent copy.
    std::vector<int> warm2 = act;
    for (int i = 100; i < 100 + extra; ++i) warm2.push_back(i);
    ASSERT_EQ(s2.solve(p2.H, p2.h, p2.G, p2.g, &warm2), QpStatus::kOptimal) << seed;
    EXPECT_LT((s2.solution() - base.z_star).lpNorm<Eigen::Infinity>(), 1e-7) << seed;
    expectOptimal(s2, p2, 1e-8, "degenerate warm " + std::to_string(seed));
  }
}

std::vector<std::string> testsetFiles() {
  std::vector<std::string> files;
  const std::string dir = NPE_QP_TESTSET_DIR;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name.size() > 3 && name.compare(name.size() - 3, 3, ".qp") == 0) {
        files.push_back(dir + "/" + name);
      }
    }
    closedir(d);
  }
  std::sort(files.begin(), files.end());
  return files;
}

TEST(QpSolver, OutsideTestSetIsSolved) {
  const std::vector<std::string> files = testsetFiles();
  ASSERT_EQ(files.size(), 40u) << "in " << NPE_QP_TESTSET_DIR;
  for (const std::string& file : files) {
    const QpProblem qp = readQpFile(file);
    QpSolver solver(qp.n, qp.m);
    ASSERT_EQ(solver.solve(qp.P, qp.q, qp.G, qp.h), QpStatus::kOptimal) << file;
    const VectorXd& z = solver.solution();
    const VectorXd lambda = solver.multipliers();
    const double obj = 0.5 * z.dot(qp.P * z) + qp.q.dot(z);
    EXPECT_NEAR(obj, qp.objective_ref, 1e-8 * std::max(1.0, std::abs(qp.objective_ref))) << file;
    const Kkt k = kktResiduals(qp.P, qp.q, qp.G, qp.h, z, lambda);
    EXPECT_LT(k.stationarity, 1e-8) << file;
    EXPECT_LT(k.primal, 1e-8) << file;
    EXPECT_LT(k.dual, 1e-8) << file;
    EXPECT_LT(k.complementarity, 1e-8) << file;
    EXPECT_LT((z - qp.x_ref).lpNorm<Eigen::Infinity>(),
              1e-6 * (1.0 + qp.x_ref.lpNorm<Eigen::Infinity>()))
        << file;
    // Same with a warm start from the reference active set.
    std::vector<int> warm;
    for (int i = 0; i < qp.m; ++i) {
      if (qp.lambda_ref[i] > 1e-12) warm.push_back(i);
    }
    ASSERT_EQ(solver.solve(qp.P, qp.q, qp.G, qp.h, &warm), QpStatus::kOptimal) << file;
    EXPECT_LE(solver.info().iterations, 1) << file;
    EXPECT_NEAR(0.5 * solver.solution().dot(qp.P * solver.solution()) + qp.q.dot(solver.solution()),
                qp.objective_ref, 1e-8 * std::max(1.0, std::abs(qp.objective_ref)))
        << file;
  }
}

TEST(QpFile, MalformedFilesThrowWithLine) {
  EXPECT_THROW(readQpFile("/nonexistent/file.qp"), std::runtime_error);
  const std::string good =
      "n 2\nm 1\nP\n1 0\n0 1\nq\n0 0\nG\n1 1\nh\n1\nx_ref\n0 0\n"
      "lambda_ref\n0\nobjective_ref 0\n";
  EXPECT_NO_THROW(parseQpText(good, "good.qp"));
  std::string bad = good;
  bad.replace(bad.find("1 1\nh"), 3, "1 x");
  try {
    parseQpText(bad, "bad.qp");
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.qp:9:"), std::string::npos) << e.what();
  }
  EXPECT_THROW(parseQpText("n 2\nm 1\nP\n1 0\n", "short.qp"), std::runtime_error);
  EXPECT_THROW(parseQpText(good + "junk\n", "long.qp"), std::runtime_error);
}

TEST(QpSolver, SolveFactorizedMatchesSolve) {
  std::mt19937 rng(31);
  QpSolver a(40, 200), b(40, 200);
  for (int seed = 0; seed < 10; ++seed) {
    const Problem p = randomProblem(rng, 40, 200, 2 + seed);
    ASSERT_EQ(a.solve(p.H, p.h, p.G, p.g), QpStatus::kOptimal);
    ASSERT_TRUE(b.factorize(p.H));
    ASSERT_EQ(b.solveFactorized(p.h, p.G, p.g), QpStatus::kOptimal);
    EXPECT_LT((a.solution() - b.solution()).lpNorm<Eigen::Infinity>(), 1e-12);
    EXPECT_LT((a.multipliers() - b.multipliers()).lpNorm<Eigen::Infinity>(), 1e-12);
    EXPECT_EQ(a.activeSet(), b.activeSet());
    EXPECT_EQ(a.info().iterations, b.info().iterations);
    // A solve() in between does not disturb the factorisation kept for solveFactorized().
    const Problem other = randomProblem(rng, 40, 200, 3);
    ASSERT_EQ(b.solve(other.H, other.h, other.G, other.g), QpStatus::kOptimal);
    const std::vector<int> warm = a.activeSet();
    ASSERT_EQ(b.solveFactorized(p.h, p.G, p.g, &warm), QpStatus::kOptimal);
    EXPECT_LT((a.solution() - b.solution()).lpNorm<Eigen::Infinity>(), 1e-10);
    EXPECT_LE(b.info().iterations, 1);
  }
}

TEST(QpSolver, NoAllocationInsideSolve) {
  std::mt19937 rng(8);
  const Problem p = randomProblem(rng, 40, 200, 6);
  const Problem p2 = randomProblem(rng, 40, 200, 9);
  QpSolver solver(40, 200);
  ASSERT_TRUE(solver.factorize(p.H));
  std::vector<int> warm;
  warm.reserve(64);
  // Fewer rows than the maximum must not reallocate either.
  const Eigen::Ref<const MatrixXd> G150 = p2.G.topRows(150);
  const Eigen::Ref<const VectorXd> g150 = p2.g.head(150);

  g_allocations = 0;
  g_count_allocations = true;
  const QpStatus cold = solver.solve(p.H, p.h, p.G, p.g);
  warm.assign(solver.activeSet().begin(), solver.activeSet().end());
  const QpStatus warm_st = solver.solve(p.H, p.h, p.G, p.g, &warm);
  const int warm_iterations = solver.info().iterations;
  const QpStatus fact = solver.solveFactorized(p.h, p.G, p.g, &warm);
  const QpStatus other = solver.solve(p2.H, p2.h, G150, g150);
  const double lam0 = solver.multipliers()[0];
  g_count_allocations = false;
  const long allocations = g_allocations;

  // The counter itself works: an Eigen temporary and a std::vector are seen.
  g_allocations = 0;
  g_count_allocations = true;
  {
    VectorXd probe = p.h * 2.0;
    std::vector<int> probe2(3, 1);
    EXPECT_GT(probe.sum() + probe2.size(), -1e300);
  }
  g_count_allocations = false;
  EXPECT_GE(g_allocations.load(), NPE_COUNT_MALLOC ? 2 : 1);

  EXPECT_EQ(allocations, 0) << (NPE_COUNT_MALLOC ? "operator new + malloc counted"
                                                 : "operator new counted");
  EXPECT_EQ(cold, QpStatus::kOptimal);
  EXPECT_EQ(warm_st, QpStatus::kOptimal);
  EXPECT_EQ(fact, QpStatus::kOptimal);
  EXPECT_EQ(other, QpStatus::kOptimal);
  EXPECT_LE(warm_iterations, 1);
  EXPECT_EQ(solver.multipliers().size(), 150);
  EXPECT_GE(lam0, 0.0);
}

}  // namespace
}  // namespace npe

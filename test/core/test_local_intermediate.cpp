// The local intermediate (LocalIntermediate): an element's local QP solved at the tick's theta
// with soft state rows. Ground truth: the same local QP with a slack variable on every state
// row, built here from the LocalQp's own matrices and solved by our QP solver: the soft set's
// packing (a few slacks, grown by the multiplier rule) must give its solution wherever the
// soft set fits.
#include "npe_control/core/local_intermediate.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <random>

#include "../common/alloc_counter.h"  // after all system and Eigen headers

namespace npe {
namespace {

using test::kConfig;

class LocalIntermediateTest : public ::testing::Test {
 protected:
  LocalIntermediateTest()
      : settings_(loadSettings(kConfig)),
        problem_(settings_, settings_.model.horizon),
        nlp_(problem_),
        builder_(problem_) {}

  // The NLP at (x0, refs) and its element's local QP as a snapshot (the worker's path).
  std::unique_ptr<LocalSnapshot> snapshotAt(const Vector12& x0, const Eigen::VectorXd& refs) {
    const NlpStatus st = nlp_.solve(x0, refs, problem_.UHover());
    EXPECT_TRUE(st == NlpStatus::kSolved || st == NlpStatus::kElastic) << toString(st);
    TableElement e;
    BuildInfo info;
    EXPECT_TRUE(builder_.build(x0, refs, Vector6::Zero(), nlp_.solution(), e, info))
        << toString(info.status);
    auto s = std::make_unique<LocalSnapshot>(problem_);
    EXPECT_TRUE(
        s->fill(builder_.localQp(), x0, refs, Vector6::Zero(), nlp_.solution(), settings_.nlp));
    x0_ = x0;
    refs_ = refs;
    U_ = nlp_.solution();
    return s;
  }

  // The soft local QP with a slack on every state row at (x, refs, d), solved: U* + Ubar.
  Eigen::VectorXd groundTruth(const Vector12& x, const Eigen::VectorXd& refs, const Vector6& d,
                              int* soft = nullptr, int* violated = nullptr) {
    const LocalQp& q = builder_.localQp();
    const int n = problem_.numInputs(), ns = problem_.numStateRows(), m = q.numRows();
    const double rho = settings_.nlp.elastic_linear, eps = settings_.nlp.elastic_quadratic;
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n + ns, n + ns);
    Eigen::MatrixXd G = Eigen::MatrixXd::Zero(m + ns, n + ns);
    H.topLeftCorner(n, n) = q.H;
    H.diagonal().tail(ns).setConstant(eps);
    G.topLeftCorner(m, n) = q.Gamma;
    G.block(0, n, ns, ns) = -Eigen::MatrixXd::Identity(ns, ns);
    G.block(m, n, ns, ns) = -Eigen::MatrixXd::Identity(ns, ns);
    const Vector12 xbar = MpcProblem::stateError(x, q.nominal.x[0]);
    Eigen::VectorXd h = Eigen::VectorXd::Constant(n + ns, rho), g = Eigen::VectorXd::Zero(m + ns);
    h.head(n) = q.h0 + q.Hx * xbar + q.Hr * (refs - refs_) + q.Hd * d;
    g.head(m) = q.gamma0 + q.Gx0 * xbar + q.Gd0 * d;
    QpSolver qp(n + ns, m + ns);
    EXPECT_EQ(qp.solve(H, h, G, g), QpStatus::kOptimal);
    if (violated) *violated = static_cast<int>((g.head(ns).array() < 0.0).count());
    if (soft) {
      *soft = 0;
      for (int i = 0; i < ns; ++i) *soft += qp.solution()[n + i] > 1e-9;
    }
    return (U_ + qp.solution().head(n)).cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
  }

  // Random points about the snapshot's: the local intermediate's plan is the ground truth's.
  // Returns how many points needed slacks.
  int agreesWithGroundTruth(LocalIntermediate& li, double size, unsigned seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n01(0.0, 1.0);
    int softened = 0;
    Eigen::VectorXd planned(problem_.numInputs());
    for (int trial = 0; trial < 30; ++trial) {
      Vector12 x = x0_;
      for (int i = 0; i < 12; ++i) x[i] += size * n01(rng);
      Eigen::VectorXd refs = refs_;
      for (int k = 0; k < problem_.horizon(); ++k)
        refs.segment<3>(12 * k) += size * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
      Vector6 d = Vector6::Zero();
      for (int i = 0; i < kNd; ++i) d[i] = 0.1 * size * n01(rng);
      Vector4 u;
      int soft = 0, violated = 0;
      const Eigen::VectorXd truth = groundTruth(x, refs, d, &soft, &violated);
      const bool solved = li.compute(x, refs, d, u);
      // It declines only where its slacks cannot hold the rows violated at Ubar = 0 or the
      // ones the solution violates.
      const int slacks = LocalIntermediate::maxSoft(problem_);
      if (!solved) {
        EXPECT_TRUE(violated > slacks || soft > slacks) << "trial " << trial;
        continue;
      }
      li.plannedInputs(planned);
      for (int j = 0; j < planned.size(); ++j)
        EXPECT_NEAR(planned[j], truth[j], 1e-7 * (problem_.UMax()[j] - problem_.UMin()[j]))
            << "trial " << trial << " input " << j;
      EXPECT_EQ(u, planned.head<kNu>());
      EXPECT_EQ(li.info().soft_rows >= soft, true);
      softened += soft > 0;
    }
    return softened;
  }

  NpeSettings settings_;
  MpcProblem problem_;
  NlpSolver nlp_;
  ElementBuilder builder_;
  Vector12 x0_;
  Eigen::VectorXd refs_, U_;
};

TEST_F(LocalIntermediateTest, WithoutASnapshotItDeclines) {
  LocalIntermediate li(problem_);
  EXPECT_FALSE(li.ready());
  Vector4 u = Vector4::Constant(7.0);
  EXPECT_FALSE(
      li.compute(Vector12::Zero(), problem_.constantReference({0, 0, 1}, 0), Vector6::Zero(), u));
  EXPECT_EQ(u, Vector4::Constant(7.0));
}

TEST_F(LocalIntermediateTest, AtItsPointItIsTheNlpsInput) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  auto s = snapshotAt(x0, problem_.constantReference({2.0, 0.0, 1.5}, 0.0));
  LocalIntermediate li(problem_);
  li.swap(s);
  ASSERT_TRUE(li.ready());
  EXPECT_FALSE(s->valid);  // the empty one came back
  Vector4 u;
  ASSERT_TRUE(li.compute(x0_, refs_, Vector6::Zero(), u));
  for (int j = 0; j < kNu; ++j) EXPECT_NEAR(u[j], U_[j], settings_.nlp.accept_max_ubar);
  EXPECT_LE(li.info().slack_max, settings_.nlp.accept_max_violation);
}

TEST_F(LocalIntermediateTest, ItSolvesTheSoftLocalQpNearAndFarFromItsPoint) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  x0[kVx] = 1.0;
  auto s = snapshotAt(x0, problem_.constantReference({2.0, 0.0, 1.5}, 0.0));
  LocalIntermediate li(problem_);
  li.swap(s);
  agreesWithGroundTruth(li, 1e-3, 1);
  // Far enough that the linearised bounds cannot all hold: slacks in use.
  EXPECT_GT(agreesWithGroundTruth(li, 0.3, 2), 0);
}

TEST_F(LocalIntermediateTest, AnElasticSolutionsQpNeedsItsSlacks) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  x0[kRoll] = settings_.bounds.roll_max_rad + 0.05;
  x0[kWx] = 1.0;
  auto s = snapshotAt(x0, problem_.constantReference({0.0, -2.0, 1.5}, 0.0));
  ASSERT_EQ(nlp_.info().status, NlpStatus::kElastic);
  LocalIntermediate li(problem_);
  li.swap(s);
  Vector4 u;
  ASSERT_TRUE(li.compute(x0_, refs_, Vector6::Zero(), u));
  EXPECT_GT(li.info().soft_rows, 0);
  EXPECT_GT(li.info().slack_max, 0.0);
  EXPECT_EQ(agreesWithGroundTruth(li, 1e-3, 3), 30);
}

// The objective by which the scheduler picks this plan or the linear MPC's: the elastic NLP's,
// J + sum_i rho c_i + eps c_i^2 / 2, on a rollout of the model's step (ground truth here).
TEST_F(LocalIntermediateTest, ObjectiveIsTheElasticNlpsOnTheNonlinearModel) {
  LocalIntermediate li(problem_);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  x0[kRoll] = 0.55;
  x0[kWx] = 2.0;  // rolls past its bound: some rows violated
  const Eigen::VectorXd refs = problem_.constantReference({0.0, -2.0, 1.5}, 0.3);
  Vector6 d;
  d << 0.3, -0.2, 0.1, 0.01, 0.0, -0.01;
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double rho = settings_.nlp.elastic_linear, eps = settings_.nlp.elastic_quadratic;
  int violated = 0;
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::VectorXd U = problem_.UHover();
    for (int i = 0; i < U.size(); ++i)
      U[i] += 0.1 * (problem_.UMax()[i] - problem_.UMin()[i]) * n01(rng);
    std::vector<Vector12, Eigen::aligned_allocator<Vector12>> x(problem_.horizon() + 1);
    x[0] = x0;
    for (int k = 0; k < problem_.horizon(); ++k)
      x[k + 1] = problem_.model().step(x[k], U.segment<kNu>(kNu * k), d);
    Eigen::VectorXd g(problem_.numStateRows());
    problem_.stateConstraints(x, g);
    double expected = problem_.cost(x, refs, U, d);
    for (int i = 0; i < g.size(); ++i)
      if (g[i] > 0.0) expected += g[i] * (rho + 0.5 * eps * g[i]), ++violated;
    EXPECT_NEAR(li.objective(x0, refs, d, U), expected, 1e-12 * (1.0 + expected));
  }
  EXPECT_GT(violated, 0);
}

TEST_F(LocalIntermediateTest, NonFiniteInputIsDeclinedAndComputeDoesNotAllocate) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  auto s = snapshotAt(x0, problem_.constantReference({2.0, 0.0, 1.5}, 0.0));
  LocalIntermediate li(problem_);
  li.swap(s);
  Vector4 u;
  Vector12 bad = x0_;
  bad[kVy] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(li.compute(bad, refs_, Vector6::Zero(), u));
  std::mt19937_64 rng(4);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> points(50, x0_);
  for (auto& p : points)
    for (int i = 0; i < 12; ++i) p[i] += 0.2 * n01(rng);
  Eigen::VectorXd planned(problem_.numInputs());
  g_allocations = 0;
  g_count_allocations = true;
  int solved = 0;
  for (const auto& p : points) {
    solved += li.compute(p, refs_, Vector6::Zero(), u);
    li.plannedInputs(planned);
    li.swap(s);  // and back: the hand-over is pointers only
    li.swap(s);
  }
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_GT(solved, 40);
}

}  // namespace
}  // namespace npe

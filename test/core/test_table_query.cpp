// ControllerTable::query()'s rejection bounds and its exact-stationarity rule. Ground truth:
// the full linear test at the displaced theta, and the stationarity ratios the checks report.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/validity.h"

#include <gtest/gtest.h>

#include "../common/elements.h"
#include "../common/test_util.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include "../common/alloc_counter.h"

namespace npe {
namespace {

class TableQueryTest : public ::testing::Test {
 protected:
  TableQueryTest()
      : settings_(test::shipped()),
        problem_(settings_, settings_.model.horizon),
        nlp_(problem_),
        builder_(problem_),
        checker_(problem_) {}

  std::unique_ptr<TableElement> makeElement(const Vector12& x0, const Eigen::VectorXd& refs) {
    return test::makeElement(nlp_, builder_, problem_, x0, refs);
  }

  NpeSettings settings_;
  MpcProblem problem_;
  NlpSolver nlp_;
  ElementBuilder builder_;
  ValidityChecker checker_;
};

// A linear-test rejection with reach R still rejects at theta + s g / |g| for s < R, g the
// rejecting quantity's gradient direction (the direction it recovers fastest in), and at
// random displacements of length < R: checked with the full, unscreened linear test.
TEST_F(TableQueryTest, ARejectionHoldsWithinItsReach) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.0;
  auto e = makeElement(x0, problem_.constantReference({1.0, 0.0, 1.0}, 0.0));
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  int rejections = 0, with_reach = 0, displaced = 0;
  for (int trial = 0; trial < 300; ++trial) {
    Vector12 x = x0;
    x[kVx] = 3.0 * n01(rng);
    x[kVz] = 1.0 * n01(rng);
    x[kPitch] = 0.3 * n01(rng);
    const Eigen::VectorXd refs =
        problem_.constantReference({1.0 + n01(rng), n01(rng), 1.0 + 0.5 * n01(rng)}, 0.0);
    e->screen.anchored = false;
    checker_.theta(*e, x, refs, Vector6::Zero());
    KktReport r;
    if (checker_.linearTest(*e, r)) continue;
    ++rejections;
    if (!(r.reject_reach > 0.0) || !std::isfinite(r.reject_reach)) continue;
    ++with_reach;
    const Eigen::VectorXd theta = checker_.lastTheta();
    // Random directions, and every coordinate direction, at 0.999 of the reach: the
    // displaced point as a state and references (theta is linear in them).
    for (int dir = 0; dir < 40; ++dir) {
      Eigen::VectorXd step = Eigen::VectorXd::Zero(theta.size());
      if (dir < 20) {
        for (int i = 0; i < step.size(); ++i) step[i] = n01(rng);
      } else {
        step[(dir * 7) % step.size()] = 1.0;
      }
      step *= 0.999 * r.reject_reach / step.norm();
      Vector12 xd = x;
      xd += step.head<kNx>();
      Eigen::VectorXd rd = refs;
      for (int k = 0; k < problem_.horizon(); ++k)
        for (int j = 0; j < kRefPerStep; ++j)
          rd[kNx * k + kRefIndex[j]] += step[kNx + kRefPerStep * k + j];
      const Vector6 dd = step.tail<kNd>();
      e->screen.anchored = false;
      checker_.theta(*e, xd, rd, dd);
      KktReport rr;
      EXPECT_FALSE(checker_.linearTest(*e, rr)) << "trial " << trial << " direction " << dir;
      ++displaced;
    }
  }
  EXPECT_GT(rejections, 50);
  EXPECT_GT(with_reach, 20);
  EXPECT_GT(displaced, 800);
}

// During a hold, a valid but inexact element met first gives way to a valid exact one further
// back; without the rule (or when none is exact) the first valid one serves.
TEST_F(TableQueryTest, AnExactElementServesAHoldBeforeAnInexactOneMetFirst) {
  Vector12 hold = Vector12::Zero();
  hold[kPz] = 1.0;
  const Eigen::VectorXd refs = problem_.constantReference({0.0, 0.0, 1.0}, 0.0);
  // Solved a little off the hold point: valid there, but not exact.
  Vector12 off = hold;
  off[kPx] = 0.15;
  off[kVx] = -0.1;
  ControllerTable table(problem_, 10);
  table.insert(makeElement(hold, refs), 1.0);  // id 1, exact at the hold
  table.insert(makeElement(off, problem_.constantReference({0.15, 0.0, 1.0}, 0.0)), 2.0);
  ASSERT_EQ(table.elements()[0]->id, 2u);
  KktReport exact, inexact;
  ASSERT_TRUE(checker_.check(*table.elements()[1], hold, refs, Vector6::Zero(), exact));
  ASSERT_TRUE(checker_.check(*table.elements()[0], hold, refs, Vector6::Zero(), inexact));
  ASSERT_GT(inexact.stationarity, 10.0 * exact.stationarity);
  const double threshold = 0.5 * inexact.stationarity;

  QueryResult q = table.query(hold, refs, Vector6::Zero(), 3.0);  // no rule: the first
  EXPECT_EQ(q.id, 2u);
  q = table.query(hold, refs, Vector6::Zero(), 4.0, threshold);
  EXPECT_EQ(q.id, 1u);
  EXPECT_TRUE(q.exact_search);
  EXPECT_LE(q.last_report.stationarity, threshold);  // the serving element's report
  EXPECT_EQ(table.elements()[0]->id, 1u);
  // The exact one is at the front now: it serves without a search.
  q = table.query(hold, refs, Vector6::Zero(), 5.0, threshold);
  EXPECT_EQ(q.id, 1u);
  EXPECT_FALSE(q.exact_search);
  EXPECT_EQ(q.checked, 1);
  // None exact: the first valid one serves, with its own report.
  ControllerTable only_inexact(problem_, 10);
  only_inexact.insert(std::make_unique<TableElement>(*table.elements()[1]), 1.0);
  q = only_inexact.query(hold, refs, Vector6::Zero(), 6.0, threshold);
  EXPECT_TRUE(q.found);
  EXPECT_EQ(q.id, 2u);
  EXPECT_TRUE(q.exact_search);
  EXPECT_TRUE(q.exact_search_done);
  EXPECT_DOUBLE_EQ(q.last_report.stationarity, inexact.stationarity);
}

// Behind many valid inexact elements the search for the exact one is spread over ticks: each
// tick runs a bounded number of tests, the first valid element serves meanwhile, and the
// search is reported done only when it reached the end.
TEST_F(TableQueryTest, TheExactSearchIsSpreadOverTicks) {
  Vector12 hold = Vector12::Zero();
  hold[kPz] = 1.0;
  const Eigen::VectorXd refs = problem_.constantReference({0.0, 0.0, 1.0}, 0.0);
  ControllerTable table(problem_, 20);
  table.insert(makeElement(hold, refs), 1.0);  // id 1: exact, at the back
  const int inexact = 8;
  for (int m = 0; m < inexact; ++m) {
    Vector12 off = hold;
    off[kPx] = 0.1 + 0.01 * m;
    off[kVx] = -0.05;
    table.insert(makeElement(off, problem_.constantReference({off[kPx], 0.0, 1.0}, 0.0)), 2.0);
  }
  // Every inexact one is valid at the hold: the worst case for the search.
  double threshold = 1.0;
  for (int m = 0; m < inexact; ++m) {
    KktReport r;
    ASSERT_TRUE(checker_.check(*table.elements()[m], hold, refs, Vector6::Zero(), r));
    threshold = std::min(threshold, 0.5 * r.stationarity);
  }
  const std::uint32_t front = table.elements()[0]->id;
  int ticks = 0;
  QueryResult q;
  // A tick far away first: every element rejected, bounds and retests armed.
  Vector12 far = hold;
  far[kVx] = 3.0;
  far[kRoll] = 0.5;
  g_allocations = 0;
  g_count_allocations = true;
  table.query(far, refs, Vector6::Zero(), 2.5, threshold);
  table.query(far, refs, Vector6::Zero(), 2.6, threshold);
  do {
    q = table.query(hold, refs, Vector6::Zero(), 3.0 + ticks, threshold);
    ++ticks;
    ASSERT_TRUE(q.found);
    EXPECT_LE(q.checked + 4 * q.nonlinear_checked, 5 + 12 + 5);  // first valid, budget, overrun
    if (q.id != 1u) {
      EXPECT_EQ(q.id, front);  // the first valid one serves while the search goes on
      EXPECT_FALSE(q.exact_search_done);
    }
  } while (q.id != 1u && ticks < 20);
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0) << "the query allocated";
  EXPECT_EQ(q.id, 1u);
  EXPECT_GT(ticks, 1);  // it did not fit in one tick
  EXPECT_EQ(table.elements()[0]->id, 1u);
}

// Successor links: the element that took over from a failing server is tested first the
// next time that server fails, ahead of elements used more recently; the one that serves is
// valid by an independent check; without links (or once the successor is evicted and its slot
// holds another element) the LRU order decides.
TEST_F(TableQueryTest, AFailingServerHandsOverToItsLastSuccessorFirst) {
  const Vector12 hover = test::hoverState({0.0, 0.0, 1.0}, 0.0);
  const Eigen::VectorXd refs = problem_.constantReference({0.0, 0.0, 1.0}, 0.0);
  Vector12 fast = hover;  // a point the hover element does not cover
  fast[kVx] = 2.0;
  fast[kPitch] = 0.3;
  ASSERT_EQ(settings_.table.successor_links, 2);
  auto fill = [&](ControllerTable& table) {
    table.insert(makeElement(fast, refs), 1.0);  // id 1: B, the successor
    for (int m = 0; m < 4; ++m) {                // ids 2-5: flying sideways, valid at neither point
      Vector12 side = hover;
      side[kVy] = 1.2 + 0.4 * m;
      side[kRoll] = -0.25;
      table.insert(makeElement(side, refs), 1.0);
    }
    table.insert(makeElement(hover, refs), 1.0);  // id 6: A, serves at the hover
  };
  ControllerTable table(problem_, 6);
  fill(table);
  // Ground truth at both points: at `fast` only B is valid, at the hover only A.
  for (const auto& e : table.elements()) {
    KktReport r;
    EXPECT_EQ(checker_.check(*e, fast, refs, Vector6::Zero(), r), e->id == 1u) << e->id;
    EXPECT_EQ(checker_.check(*e, hover, refs, Vector6::Zero(), r), e->id == 6u) << e->id;
  }
  QueryResult q = table.query(hover, refs, Vector6::Zero(), 2.0);
  ASSERT_EQ(q.id, 6u);
  q = table.query(fast, refs, Vector6::Zero(), 2.1);  // A fails: the scan finds B at the back
  ASSERT_EQ(q.id, 1u);
  EXPECT_FALSE(q.successor);
  EXPECT_EQ(q.successor_tests, 0);
  q = table.query(hover, refs, Vector6::Zero(), 2.2);  // B fails: A (next in LRU order)
  ASSERT_EQ(q.id, 6u);
  table.moveToBack(1);  // B behind the four again
  ASSERT_EQ(table.elements().back()->id, 1u);
  q = table.query(fast, refs, Vector6::Zero(), 2.3);
  EXPECT_EQ(q.id, 1u);
  EXPECT_TRUE(q.successor);
  EXPECT_EQ(q.successor_tests, 1);
  EXPECT_EQ(q.checked + q.retested, 2);  // A, then B: none of the four in between

  // Links off: the same sequence tests every element between A and B.
  NpeSettings off = settings_;
  off.table.successor_links = 0;
  MpcProblem off_problem(off, off.model.horizon);
  ControllerTable lru(off_problem, 6);
  fill(lru);
  lru.query(hover, refs, Vector6::Zero(), 2.0);
  lru.query(fast, refs, Vector6::Zero(), 2.1);
  lru.query(hover, refs, Vector6::Zero(), 2.2);
  lru.moveToBack(1);
  q = lru.query(fast, refs, Vector6::Zero(), 2.3);
  EXPECT_EQ(q.id, 1u);
  EXPECT_FALSE(q.successor);
  EXPECT_EQ(q.successor_tests, 0);
  EXPECT_EQ(q.examined(), 6);  // A, the four (tested or passed over by their bound), B

  // B evicted and its slot given to a new element: the stale link is not followed.
  q = table.query(hover, refs, Vector6::Zero(), 2.4);
  ASSERT_EQ(q.id, 6u);
  table.moveToBack(1);
  ASSERT_EQ(table.elements().back()->id, 1u);
  Vector12 back = hover;
  back[kVy] = -1.5;
  back[kRoll] = 0.25;
  table.insert(makeElement(back, refs), 3.0);  // evicts B (the least recently used), takes its slot
  for (const auto& e : table.elements()) {
    EXPECT_NE(e->id, 1u);
    KktReport r;
    EXPECT_FALSE(checker_.check(*e, fast, refs, Vector6::Zero(), r)) << e->id;
  }
  q = table.query(hover, refs, Vector6::Zero(), 2.5);  // the new one fails, A serves
  ASSERT_EQ(q.id, 6u);
  g_allocations = 0;
  g_count_allocations = true;
  q = table.query(fast, refs, Vector6::Zero(), 2.6);
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0) << "the query allocated";
  EXPECT_FALSE(q.found);
  EXPECT_EQ(q.successor_tests, 0);
  EXPECT_EQ(q.examined(), 6);
}

// A non-finite query point drops every bound (nothing is known about the path), and the next
// finite query decides as a fresh table would.
TEST_F(TableQueryTest, ANonFinitePointDropsTheBounds) {
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.0;
  const Eigen::VectorXd refs = problem_.constantReference({0.0, 0.0, 1.0}, 0.0);
  ControllerTable table(problem_, 10);
  table.insert(makeElement(x0, refs), 1.0);
  Vector12 far = x0;
  far[kVx] = 4.0;
  far[kRoll] = 0.5;
  EXPECT_FALSE(table.query(far, refs, Vector6::Zero(), 2.0).found);
  QueryResult q = table.query(far, refs, Vector6::Zero(), 3.0);
  EXPECT_FALSE(q.found);
  EXPECT_EQ(q.skipped + q.retested, 1);  // the bound (or the one quantity) decided
  EXPECT_EQ(q.examined(), 1);
  Vector12 bad = far;
  bad[kVy] = std::nan("");
  EXPECT_FALSE(table.query(bad, refs, Vector6::Zero(), 4.0).found);
  q = table.query(x0, refs, Vector6::Zero(), 5.0);
  EXPECT_TRUE(q.found);
  EXPECT_EQ(q.skipped, 0);
}

// With no valid element, one that fails the nonlinear test on stationarity alone (ratio <=
// near_eps, rollout feasible, complementarity within delta) flies the tick: decided as the
// KKT report of an independent check says, at random points about the element's. Its command
// is closer to the NLP's own first input, re-solved at the point, than the law's input alone.
TEST_F(TableQueryTest, ANearlyValidElementFliesAMissOnlyWhenItFailsOnStationarityAlone) {
  NpeSettings s = settings_;
  s.validity.near_eps = 0.5;
  MpcProblem near_problem(s, s.model.horizon);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.0;
  const Eigen::VectorXd refs0 = problem_.constantReference({1.0, 0.0, 1.0}, 0.0);
  ControllerTable table(near_problem, 10);
  table.insert(makeElement(x0, refs0), 1.0);
  const TableElement& e = *table.elements()[0];
  ValidityChecker reference(near_problem);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01;
  int valid = 0, near = 0, neither = 0, closer = 0;
  for (int trial = 0; trial < 400; ++trial) {
    Vector12 x = x0;
    x[kVx] = 0.6 * n01(rng);
    x[kVz] = 0.3 * n01(rng);
    x[kPitch] = 0.15 * n01(rng);
    const Eigen::VectorXd refs =
        problem_.constantReference({1.0 + 0.3 * n01(rng), 0.3 * n01(rng), 1.0}, 0.0);
    KktReport r;
    const bool ok = reference.check(e, x, refs, Vector6::Zero(), r);
    const ValiditySettings& v = s.validity;
    const bool expect_near = !ok && r.result == CheckResult::kStationarity &&
                             r.stationarity <= v.near_eps && r.complementarity <= v.delta &&
                             r.max_g <= v.tol_g;
    const Vector4 u_ref = reference.control(e);
    const Vector4 u_law = reference.lastInputs().head<kNu>();
    const QueryResult q = table.query(x, refs, Vector6::Zero(), 2.0 + trial);
    ASSERT_EQ(q.found, ok) << trial;
    ASSERT_EQ(q.near, expect_near) << trial << " stationarity " << r.stationarity;
    if (ok) ++valid;
    if (!ok && !expect_near) ++neither;
    if (!expect_near) continue;
    ++near;
    EXPECT_EQ(q.near_id, e.id);
    EXPECT_DOUBLE_EQ(q.near_stationarity, r.stationarity);
    EXPECT_LT((q.near_u - u_ref).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((table.nearInputs() - reference.lastInputs()).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_EQ(nlp_.solve(x, refs, reference.lastInputs()), NlpStatus::kSolved);
    const Vector4 u_nlp = nlp_.solution().head<kNu>();
    const Eigen::Array4d scale = problem_.uMax() - problem_.uMin();
    closer += ((q.near_u - u_nlp).array() / scale).abs().maxCoeff() <
              ((u_law - u_nlp).array() / scale).abs().maxCoeff();
  }
  std::printf(
      "valid %d, nearly valid %d, neither %d; command closer to the NLP's than the law's "
      "in %d of %d\n",
      valid, near, neither, closer, near);
  EXPECT_GE(valid, 10);
  EXPECT_GE(near, 10);
  EXPECT_GE(neither, 10);
  EXPECT_GE(closer, near * 8 / 10);
}

}  // namespace
}  // namespace npe

// Table benchmarks: element checks, queries against table size, adding an element.
// Elements are real: NLP solutions and their laws around takeoff, landing and lateral moves.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/validity.h"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>

#include <memory>
#include <random>
#include <vector>

namespace npe {
namespace {

struct Fixture {
  NpeSettings settings = loadSettings(defaultConfigPath());
  MpcProblem problem{settings, settings.model.horizon};
  // (x0, refs) nominal points and their elements, in build order.
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> x0s;
  std::vector<Eigen::VectorXd> refs;
  std::vector<std::unique_ptr<TableElement>> elements;

  // `count` elements: 100 for the small tables, spares for BM_QueryHitBack; 2060 for the
  // large ones (building them takes a few seconds, so only the /2000 benchmarks do).
  explicit Fixture(std::size_t count) {
    NlpSolver nlp(problem);
    ElementBuilder builder(problem);
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    while (elements.size() < count) {
      Vector12 x = Vector12::Zero();
      x[kPx] = 4.0 * u(rng) - 2.0;
      x[kPy] = 4.0 * u(rng) - 2.0;
      x[kPz] = 1.5 * u(rng);
      x[kVx] = 2.0 * u(rng) - 1.0;
      x[kVz] = 1.6 * u(rng) - 0.8;
      x[kPitch] = 0.3 * u(rng) - 0.15;
      const Eigen::Vector3d target(x[kPx] + 2.0 * u(rng) - 1.0, x[kPy], u(rng) < 0.5 ? 0.0 : 1.5);
      const Eigen::VectorXd r = problem.constantReference(target, 0.0);
      if (nlp.solve(x, r, problem.UHover()) != NlpStatus::kSolved) continue;
      auto e = std::make_unique<TableElement>();
      BuildInfo info;
      if (!builder.build(x, r, Vector6::Zero(), nlp.solution(), *e, info)) continue;
      e->id = static_cast<std::uint32_t>(elements.size() + 1);
      x0s.push_back(x);
      refs.push_back(r);
      elements.push_back(std::move(e));
    }
  }

  // A table of the first n elements; element `hit` is inserted last (front) or first (back).
  std::unique_ptr<ControllerTable> table(int n) const {
    auto t = std::make_unique<ControllerTable>(problem, std::max(n, 100));
    for (int i = n - 1; i >= 0; --i) t->insert(std::make_unique<TableElement>(*elements[i]), 0.0);
    return t;  // front = element 0
  }
};

const Fixture& fixture(int table_size = 100) {
  static const Fixture small(160);
  if (table_size <= 100) return small;
  static const Fixture large(2060);
  return large;
}

// The query point moves from tick to tick as in flight (the rejection bounds of
// ControllerTable::query() hold only over the path the query points take): on a circle of
// radius `radius_m` at `speed_mps`, the velocity along it, the references carried with it.
struct MovingQuery {
  Vector12 x0;
  Eigen::VectorXd refs;
  double radius_m, speed_mps;
  long tick = 0;
  void at(long t, Vector12& x, Eigen::VectorXd& r) const {
    const double w = speed_mps / radius_m, phase = w * 0.005 * static_cast<double>(t);
    const Eigen::Vector3d offset(radius_m * (std::cos(phase) - 1.0), radius_m * std::sin(phase),
                                 0.0);
    x = x0;
    r = refs;
    x.segment<3>(kPx) += offset;
    x[kVx] += -speed_mps * std::sin(phase);
    x[kVy] += speed_mps * (std::cos(phase) - 1.0);
    for (int k = 0; k < r.size() / kNx; ++k) r.segment<3>(kNx * k + kPx) += offset;
  }
};

// Near the nominal point, so that the whole linear test runs (no early exit), with the state
// moving 2 mm and 2 mm/s per tick on a circle, as it does from tick to tick in flight: the
// bound screening (TableElement::Screening) works from the anchor of an earlier tick.
void BM_ElementCheckLinear(benchmark::State& state) {
  const Fixture& f = fixture();
  ValidityChecker checker(f.problem);
  const TableElement& e = *f.elements[0];
  KktReport report;
  bool all_valid = true;
  long tick = 0;
  for (auto _ : state) {
    Vector12 x = f.x0s[0];
    const double phase = 2.0 * M_PI * static_cast<double>(tick++ % 64) / 64.0;
    x[kPx] += 0.02 * std::cos(phase);
    x[kVx] += 0.02 * std::sin(phase);
    checker.theta(e, x, f.refs[0], Vector6::Zero());
    const bool ok = checker.linearTest(e, report);
    all_valid = all_valid && ok;
    benchmark::DoNotOptimize(ok);
  }
  if (!all_valid) state.SkipWithError("linear test did not pass");
}
BENCHMARK(BM_ElementCheckLinear);

// The same check without screening (the anchor dropped before every check): every
// multiplier, input and state row evaluated (Ubar and the slack recursion formed).
void BM_ElementCheckLinearUnscreened(benchmark::State& state) {
  const Fixture& f = fixture();
  ValidityChecker checker(f.problem);
  const TableElement& e = *f.elements[0];
  Vector12 x = f.x0s[0];
  x[kVz] += 1e-4;
  KktReport report;
  for (auto _ : state) {
    e.screen.anchored = false;
    checker.theta(e, x, f.refs[0], Vector6::Zero());
    benchmark::DoNotOptimize(checker.linearTest(e, report));
  }
  if (report.result != CheckResult::kValid) state.SkipWithError("linear test did not pass");
}
BENCHMARK(BM_ElementCheckLinearUnscreened);

void BM_ElementCheckNonlinear(benchmark::State& state) {
  const Fixture& f = fixture();
  ValidityChecker checker(f.problem);
  const TableElement& e = *f.elements[0];
  Vector12 x = f.x0s[0];
  x[kVz] += 1e-4;
  KktReport report;
  checker.theta(e, x, f.refs[0], Vector6::Zero());
  for (auto _ : state)
    benchmark::DoNotOptimize(checker.nonlinearTest(e, x, f.refs[0], Vector6::Zero(), report));
  if (report.result != CheckResult::kValid) state.SkipWithError("nonlinear test did not pass");
}
BENCHMARK(BM_ElementCheckNonlinear);

// Query where the front element is valid.
void BM_QueryHitFront(benchmark::State& state) {
  const Fixture& f = fixture();
  auto table = f.table(static_cast<int>(state.range(0)));
  QueryResult q;
  for (auto _ : state) q = table->query(f.x0s[0], f.refs[0], Vector6::Zero(), 1.0);
  if (!q.found || q.position != 0) state.SkipWithError("no hit at the front");
}
BENCHMARK(BM_QueryHitFront)->Arg(1)->Arg(10)->Arg(36)->Arg(100);

// Query where only the back element is valid: the target is an element at whose nominal
// point none of the n - 1 others is valid (found in set-up), put at the back.
void BM_QueryHitBack(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Fixture& f = fixture(n);
  ValidityChecker checker(f.problem);
  int target = -1;
  std::vector<int> others;
  for (int t = 0; t < static_cast<int>(f.elements.size()) && target < 0; ++t) {
    others.clear();
    KktReport r;
    for (int i = 0;
         i < static_cast<int>(f.elements.size()) && static_cast<int>(others.size()) < n - 1; ++i)
      if (i != t && !checker.check(*f.elements[i], f.x0s[t], f.refs[t], Vector6::Zero(), r))
        others.push_back(i);
    if (static_cast<int>(others.size()) == n - 1) target = t;
  }
  if (target < 0) {
    state.SkipWithError("no element with n - 1 others invalid at its nominal point");
    return;
  }
  ControllerTable table(f.problem, std::max(n, 100));
  table.insert(std::make_unique<TableElement>(*f.elements[target]), 0.0);
  for (int i : others) table.insert(std::make_unique<TableElement>(*f.elements[i]), 0.0);
  // Within 2 mm and 0.01 m/s of the target's nominal point (0.05 mm per tick), where
  // it stays the only valid element.
  const MovingQuery path{f.x0s[target], f.refs[target], 0.002, 0.01};
  Vector12 x;
  Eigen::VectorXd r;
  QueryResult q;
  bool at_back = true;
  long checked = 0, nonlinear = 0, ticks = 0;
  for (auto _ : state) {
    state.PauseTiming();
    path.at(ticks, x, r);
    state.ResumeTiming();
    q = table.query(x, r, Vector6::Zero(), 1.0);
    state.PauseTiming();
    at_back = at_back && q.found && q.position == n - 1;
    checked += q.checked;
    nonlinear += q.nonlinear_checked;
    ++ticks;
    table.moveToBack(0);
    state.ResumeTiming();
  }
  if (!at_back) state.SkipWithError("the hit was not at the back");
  state.counters["checked"] = static_cast<double>(checked) / std::max(1L, ticks);
  state.counters["nonlinear_checked"] = static_cast<double>(nonlinear) / std::max(1L, ticks);
}
BENCHMARK(BM_QueryHitBack)->Arg(1)->Arg(10)->Arg(36)->Arg(100)->Arg(2000);

// Query that no element covers: every element is checked.
// The query moves at 2 m/s on a 1 m circle (1 cm per tick, the references with it).
void BM_QueryMiss(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Fixture& f = fixture(n);
  auto table = f.table(n);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.0;
  x0[kVx] = 2.5;
  x0[kRoll] = 0.4;
  const MovingQuery path{x0, f.problem.constantReference({3.0, -2.0, 1.0}, 1.0), 1.0, 2.0};
  Vector12 x;
  Eigen::VectorXd r;
  QueryResult q;
  bool missed = true;
  long checked = 0, nonlinear = 0, ticks = 0;
  for (auto _ : state) {
    state.PauseTiming();
    path.at(ticks, x, r);
    state.ResumeTiming();
    q = table->query(x, r, Vector6::Zero(), 1.0);
    state.PauseTiming();
    missed = missed && !q.found;
    checked += q.checked;
    nonlinear += q.nonlinear_checked;
    ++ticks;
    state.ResumeTiming();
  }
  if (!missed) state.SkipWithError("unexpected hit");
  state.counters["checked"] = static_cast<double>(checked) / std::max(1L, ticks);
  state.counters["nonlinear_checked"] = static_cast<double>(nonlinear) / std::max(1L, ticks);
}
BENCHMARK(BM_QueryMiss)->Arg(1)->Arg(10)->Arg(36)->Arg(100)->Arg(2000);

// Alg. 2 line 3: local QP + affine law from an NLP solution.
void BM_AddElement(benchmark::State& state) {
  const Fixture& f = fixture();
  NlpSolver nlp(f.problem);
  nlp.solve(f.x0s[0], f.refs[0], f.problem.UHover());
  ElementBuilder builder(f.problem);
  TableElement e;
  BuildInfo info;
  for (auto _ : state)
    benchmark::DoNotOptimize(
        builder.build(f.x0s[0], f.refs[0], Vector6::Zero(), nlp.solution(), e, info));
  state.counters["active_rows"] = info.active_rows;
}
BENCHMARK(BM_AddElement)->Unit(benchmark::kMicrosecond);

// The worker's path: the element from the local QP the NLP's SQP solved last (the one about
// its point), as NpeScheduler does, instead of building that QP again.
void BM_AddElementFromSqp(benchmark::State& state) {
  const Fixture& f = fixture();
  NlpSolver nlp(f.problem);
  nlp.solve(f.x0s[0], f.refs[0], f.problem.UHover());
  if (!nlp.localQpAtSolution()) {
    state.SkipWithError("the SQP did not give this point");
    return;
  }
  ElementBuilder builder(f.problem);
  TableElement e;
  BuildInfo info;
  for (auto _ : state)
    benchmark::DoNotOptimize(builder.build(f.x0s[0], f.refs[0], Vector6::Zero(), nlp.solution(), e,
                                           info, nullptr, nlp.localQpAtSolution()));
  state.counters["active_rows"] = info.active_rows;
}
BENCHMARK(BM_AddElementFromSqp)->Unit(benchmark::kMicrosecond);

// The worker's job on a miss with table.neighbour_regions, when it succeeds: the newest
// element's local QP solved at the missed theta, the law of that region's active set and
// both validity tests there (NpeScheduler::regionElement), in place of an NLP. The miss: a
// hover element at 1.5 m, the reference lowered until the element no longer serves (its
// vz rows become active). /0: the local QP is built (the parent's QP is not the builder's
// last); /1: the builder holds it already (the next region of the same element's QP, as
// along a climb).
void BM_RegionElement(benchmark::State& state) {
  const Fixture& f = fixture();
  const MpcProblem& p = f.problem;
  NlpSolver nlp(p);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.5;
  const Eigen::VectorXd hold = p.constantReference({0, 0, 1.5}, 0.0);
  ElementBuilder builder(p);
  TableElement parent;
  BuildInfo info;
  if (nlp.solve(x0, hold, p.UHover()) != NlpStatus::kSolved ||
      !builder.build(x0, hold, Vector6::Zero(), nlp.solution(), parent, info)) {
    state.SkipWithError("no hover element");
    return;
  }
  ValidityChecker checker(p);
  KktReport report;
  Eigen::VectorXd refs;
  for (double dz = 0.05; dz <= 1.5; dz += 0.05) {
    refs = p.constantReference({0, 0, 1.5 - dz}, 0.0);
    if (!checker.check(parent, x0, refs, Vector6::Zero(), report)) break;
  }
  Eigen::VectorXd theta(thetaSize(p.horizon()));
  computeTheta(x0, refs, Vector6::Zero(), parent.x0, parent.refs, parent.d, theta);
  std::vector<int> active;
  TableElement e;
  bool valid = false;
  const bool built = state.range(0) == 0;
  Vector12 elsewhere = x0;
  elsewhere[kPz] = 1.0;
  for (auto _ : state) {
    if (built) {  // another point's QP in the builder
      state.PauseTiming();
      builder.regionActiveSet(elsewhere, hold, parent.d, parent.U, theta, active, info);
      state.ResumeTiming();
    }
    valid = builder.regionActiveSet(parent.x0, hold, parent.d, parent.U, theta, active, info) &&
            builder.build(parent.x0, hold, parent.d, parent.U, e, info, nullptr, &builder.localQp(),
                          &active) &&
            checker.check(e, x0, refs, Vector6::Zero(), report);
    benchmark::DoNotOptimize(valid);
  }
  if (!valid) state.SkipWithError("the neighbouring region's law is not valid there");
  state.counters["active_rows"] = static_cast<double>(active.size());
}
BENCHMARK(BM_RegionElement)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace npe

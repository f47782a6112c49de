/// @file reference_checks.h
/// Reference implementations for the tests: the checks as defined on the law in double
/// precision (DenseLaw, the dense form the builder computes before it stores the element in
/// float), without the shortcuts the production code takes (bound screening, the float law
/// with its deviation bounds, the slack recursion).
#pragma once

#include "npe_control/core/local_law.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/validity.h"

#include <algorithm>
#include <cstring>

namespace npe {
namespace test {

// The linear test as defined (paper eqs. 4, 5 on eq. 7) on the double law, every row
// evaluated in order: the reference ValidityChecker::linearTest must never accept against.
inline bool referenceLinearTest(const MpcProblem& p, const DenseLaw& law, const Eigen::VectorXd& U,
                                const Eigen::VectorXd& theta, KktReport& report) {
  const ValiditySettings& v = p.settings().validity;
  report = KktReport();
  for (int i = 0; i < law.L.rows(); ++i) {
    const double lam = law.L.row(i).dot(theta) + law.l[i];
    if (lam < -v.tol_dual) {
      report.result = CheckResult::kNegativeMultiplier;
      report.row = law.active[i];
      report.value = lam;
      return false;
    }
  }
  // Rows in the order the test scans them: per step k the inputs of step k, then the inactive
  // state rows on x[k + 1] (the order decides only which row a rejection reports).
  const Eigen::VectorXd u = U + law.K * theta + law.k;
  const int n = p.numInputs(), ns = p.numStateRows(), per = p.rowsPerStep();
  int i = 0;  // next row of S (inactive state rows, ascending)
  for (int k = 0; k < p.horizon(); ++k) {
    for (int j = kNu * k; j < kNu * (k + 1); ++j) {
      const double s_up = p.UMax()[j] - u[j], s_lo = u[j] - p.UMin()[j];
      if (s_up < -v.tol_primal || s_lo < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = s_up < s_lo ? ns + j : ns + n + j;
        report.value = std::min(s_up, s_lo);
        return false;
      }
    }
    for (; i < law.S.rows() && law.inactive[i] < per * (k + 1); ++i) {
      const double slack = law.S.row(i).dot(theta) + law.s0[i];
      if (slack < -v.tol_primal) {
        report.result = CheckResult::kNegativeSlack;
        report.row = law.inactive[i];
        report.value = slack;
        return false;
      }
    }
  }
  report.result = CheckResult::kValid;
  return true;
}

// The nonlinear test on the double law at theta (U* + K theta + k, multipliers L theta + l;
// an elastic row's from the rollout).
inline bool referenceNonlinearTest(const MpcProblem& p, ValidityChecker& checker,
                                   const DenseLaw& law, const Eigen::VectorXd& U_nominal,
                                   const Eigen::VectorXd& theta, const Vector12& x0,
                                   const Eigen::VectorXd& refs, const Vector6& d,
                                   KktReport& report) {
  const Eigen::VectorXd U = U_nominal + law.K * theta + law.k;
  Eigen::VectorXd lam_rows = Eigen::VectorXd::Zero(p.numStateRows() + 2 * p.numInputs());
  for (int i = 0; i < law.L.rows(); ++i)
    lam_rows[law.active[i]] = law.L.row(i).dot(theta) + law.l[i];
  return checker.nonlinearTestAt(U, lam_rows, law.diag_h, x0, refs, d, report, &law.elastic);
}

// The double law of `e`, rebuilt from its nominal point (x0*, r*, d*, U*) with `builder`
// (deterministic: the same element again). False if the rebuild fails or differs from `e`.
inline bool rebuildDenseLaw(ElementBuilder& builder, const TableElement& e, DenseLaw& law) {
  TableElement again;
  BuildInfo info;
  // With its active and elastic rows: an element may hold another critical region of its
  // local QP than the one at theta = 0, or of its soft QP (TableSettings::neighbour_regions).
  if (!builder.build(e.x0, e.nominalRefs(), e.d, e.U, again, info, &law, nullptr, &e.active,
                     &e.elastic))
    return false;
  auto same = [](const auto& a, const auto& b) {
    return a.size() == b.size() &&
           (a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(a.data()[0]) * a.size()) == 0);
  };
  return again.active == e.active && again.elastic == e.elastic && same(again.refs, e.refs) &&
         same(again.K, e.K) && same(again.k, e.k) && same(again.L, e.L) && same(again.lin, e.lin) &&
         same(again.dev_x, e.dev_x);
}

// Decisions of the production linear test against the reference's, counted.
struct Agreement {
  long checks = 0, accepts = 0;  // production accepts
  long reference_accepts = 0;
  long accept_disagreements = 0;  // production accepts, the reference rejects: never
  long extra_rejects = 0;         // production rejects, the reference accepts
  long row_differences = 0;       // both reject, at different rows
  void add(bool ok, const KktReport& fast, bool ref, const KktReport& full) {
    ++checks;
    accepts += ok;
    reference_accepts += ref;
    if (ok && !ref) ++accept_disagreements;
    if (!ok && ref) ++extra_rejects;
    if (!ok && !ref && (fast.row != full.row || fast.result != full.result)) ++row_differences;
  }
};

}  // namespace test
}  // namespace npe

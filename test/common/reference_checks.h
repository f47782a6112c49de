/// @file reference_checks.h
/// Reference implementations for the tests: the checks as defined, without the shortcuts
/// the production code takes (e.g. the linear test's bound screening).
#pragma once

#include "npe_control/core/local_law.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/validity.h"

#include <algorithm>

namespace npe {
namespace test {

// The linear test as defined (paper eqs. 4, 5 on eq. 7), every row evaluated in order: the
// reference the screened ValidityChecker::linearTest must agree with.
inline bool referenceLinearTest(const MpcProblem& p, const TableElement& e,
                                const Eigen::VectorXd& theta, KktReport& report) {
  const ValiditySettings& v = p.settings().validity;
  report = KktReport();
  for (int i = 0; i < e.L.rows(); ++i) {
    const double lam = e.L.row(i).dot(theta) + e.l[i];
    if (lam < -v.tol_dual) {
      report.result = CheckResult::kNegativeMultiplier;
      report.row = e.active[i];
      report.value = lam;
      return false;
    }
  }
  const Eigen::VectorXd u = e.U + e.K * theta + e.k;
  const int n = p.numInputs(), ns = p.numStateRows();
  for (int j = 0; j < n; ++j) {
    const double s_up = p.UMax()[j] - u[j], s_lo = u[j] - p.UMin()[j];
    if (s_up < -v.tol_primal || s_lo < -v.tol_primal) {
      report.result = CheckResult::kNegativeSlack;
      report.row = s_up < s_lo ? ns + j : ns + n + j;
      report.value = std::min(s_up, s_lo);
      return false;
    }
  }
  for (int i = 0; i < e.S.rows(); ++i) {
    const double slack = e.S.row(i).dot(theta) + e.s0[i];
    if (slack < -v.tol_primal) {
      report.result = CheckResult::kNegativeSlack;
      report.row = e.inactive[i];
      report.value = slack;
      return false;
    }
  }
  report.result = CheckResult::kValid;
  return true;
}

}  // namespace test
}  // namespace npe

/// @file elements.h
/// Table elements for the tests, made as the worker makes them: the NLP, then the law.
#pragma once

#include "npe_control/core/local_law.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/nlp.h"

#include <gtest/gtest.h>

#include <memory>

namespace npe {
namespace test {

/// The element at the nominal point (x0, refs, no disturbance): the NLP from hover, then the
/// law of its solution. Fails the calling test if either fails. With `dense`, also the law
/// in double precision.
inline std::unique_ptr<TableElement> makeElement(NlpSolver& nlp, ElementBuilder& builder,
                                                 const MpcProblem& problem, const Vector12& x0,
                                                 const Eigen::VectorXd& refs,
                                                 DenseLaw* dense = nullptr) {
  EXPECT_EQ(nlp.solve(x0, refs, problem.UHover()), NlpStatus::kSolved);
  auto e = std::make_unique<TableElement>();
  BuildInfo info;
  EXPECT_TRUE(builder.build(x0, refs, Vector6::Zero(), nlp.solution(), *e, info, dense))
      << toString(info.status);
  return e;
}

}  // namespace test
}  // namespace npe

/// @file numdiff.h
/// Central differences for the tests' derivative checks (ground truth, not the code's own).
#pragma once

#include <Eigen/Core>

#include <type_traits>

namespace npe {
namespace test {

/// (f(t + h) - f(t - h)) / 2h: the derivative of f at the scalar t (f's value a scalar or an
/// Eigen vector).
template <class F>
auto centralDerivative(const F& f, double t, double h) {
  using Value = std::decay_t<decltype(f(t))>;
  const Value d = (f(t + h) - f(t - h)) / (2.0 * h);
  return d;
}

/// (f(x + h e_j) - f(x - h e_j)) / 2h: the derivative of f at the vector x along its entry j.
template <class Vec, class F>
auto centralDifference(const F& f, const Vec& x, int j, double h) {
  using Value = std::decay_t<decltype(f(x))>;
  Vec xp = x, xm = x;
  xp[j] += h;
  xm[j] -= h;
  const Value d = (f(xp) - f(xm)) / (2.0 * h);
  return d;
}

/// The Jacobian of the vector-valued f at x by central differences, one column per entry of x.
template <class Vec, class F>
Eigen::MatrixXd numericalJacobian(const F& f, const Vec& x, double h) {
  Eigen::MatrixXd J(f(x).size(), x.size());
  for (int j = 0; j < x.size(); ++j) J.col(j) = centralDifference(f, x, j, h);
  return J;
}

}  // namespace test
}  // namespace npe

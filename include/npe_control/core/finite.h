/// @file finite.h
/// A branch-free finiteness check for the hot paths (QP solve, element build).
#pragma once

#include <Eigen/Core>

namespace npe {

/// True when every entry of m is finite. x * 0 is 0 for finite x and NaN for NaN or +-inf,
/// and a NaN survives the sum: one vectorised pass, where Eigen's allFinite() compares
/// coefficient by coefficient (7 % of ElementBuilder::build() in callgrind). No allocation.
template <typename Derived>
bool allFiniteFast(const Eigen::DenseBase<Derived>& m) {
  // An empty m is finite (and Eigen's redux is not asked to read its null data()).
  using Scalar = typename Derived::Scalar;
  return m.size() == 0 || (m.derived().array() * Scalar(0)).sum() == Scalar(0);
}

}  // namespace npe

/// @file riccati.h
/// Discrete algebraic Riccati equation, for the terminal cost Pf of doc/formulation.md "NLP".
#pragma once

#include <Eigen/Core>

namespace npe {

/// Solves P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA by the structured doubling algorithm
/// (quadratic convergence). Throws std::runtime_error if it does not converge (e.g. (A, B)
/// not stabilisable). Setup time only.
Eigen::MatrixXd solveDare(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                          const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R);

/// Residual |Q + A'PA - A'PB (R + B'PB)^-1 B'PA - P|_max (for tests and diagnostics).
double dareResidual(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                    const Eigen::MatrixXd& R, const Eigen::MatrixXd& P);

}  // namespace npe

/// @file qp_file.h
/// Reader of the plain-text QP format of test/data/qp_testset/README.md:
/// `minimize 1/2 x'Px + q'x subject to Gx <= h` with a reference solution.
#pragma once

#include <Eigen/Core>

#include <string>

namespace npe {

/// One problem of the outside test set, with its reference solution.
struct QpProblem {
  int n = 0;                   ///< number of variables
  int m = 0;                   ///< number of inequality rows
  Eigen::MatrixXd P;           ///< n x n Hessian (SPD)
  Eigen::VectorXd q;           ///< n linear term
  Eigen::MatrixXd G;           ///< m x n rows, G x <= h
  Eigen::VectorXd h;           ///< m right-hand side
  Eigen::VectorXd x_ref;       ///< n reference solution
  Eigen::VectorXd lambda_ref;  ///< m reference multipliers (>= 0)
  double objective_ref = 0.0;  ///< 1/2 x_ref'P x_ref + q'x_ref
  std::string name;            ///< file name without directory and extension
};

/// Read a .qp file. Setup-time only (allocates). Throws std::runtime_error with a
/// one-line reason "FILE:LINE: what" on an unreadable or malformed file.
QpProblem readQpFile(const std::string& path);

/// Same as readQpFile() from the file's text; `origin` names it in messages.
QpProblem parseQpText(const std::string& text, const std::string& origin);

}  // namespace npe

// npe_qp_solve FILE.qp [--repeat N]: solve one problem of the outside QP test set with our
// solver (cold start) and print one JSON object (doc/interfaces.md "npe_qp_solve"). The KKT
// residuals are computed here from the problem data and the returned z, lambda, not taken
// from QpInfo.
#include "npe_control/core/qp_file.h"
#include "npe_control/core/qp_solver.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

namespace {

void usage(std::FILE* out) {
  std::fprintf(out,
               "usage: npe_qp_solve FILE.qp [--repeat N]\n"
               "Solves min 1/2 x'Px + q'x s.t. Gx <= h (format: test/data/qp_testset/README.md)\n"
               "with npe's active-set QP solver, cold start, and prints one JSON object:\n"
               "status, objective, iterations, active_set_size, solve_us_median (median of N\n"
               "repeated cold solves, steady clock; default N = 1000) and kkt residuals.\n"
               "Exit status 0 when solved to optimality, 1 otherwise, 2 on bad arguments.\n");
}

}  // namespace

int main(int argc, char** argv) {
  std::string path;
  long repeat = 1000;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      usage(stdout);
      return 0;
    } else if (arg == "--repeat") {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "npe_qp_solve: --repeat needs a value\n");
        return 2;
      }
      char* end = nullptr;
      repeat = std::strtol(argv[++i], &end, 10);
      if (*end != '\0' || repeat < 1 || repeat > 100000000) {
        std::fprintf(stderr, "npe_qp_solve: bad --repeat '%s' (an integer >= 1)\n", argv[i]);
        return 2;
      }
    } else if (!arg.empty() && arg[0] == '-') {
      std::fprintf(stderr, "npe_qp_solve: unknown option '%s' (see --help)\n", arg.c_str());
      return 2;
    } else if (path.empty()) {
      path = arg;
    } else {
      std::fprintf(stderr, "npe_qp_solve: more than one file given (see --help)\n");
      return 2;
    }
  }
  if (path.empty()) {
    std::fprintf(stderr, "npe_qp_solve: no FILE.qp given (see --help)\n");
    return 2;
  }

  npe::QpProblem p;
  try {
    p = npe::readQpFile(path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "npe_qp_solve: %s\n", e.what());
    return 1;
  }

  npe::QpSolver solver(p.n, p.m);
  std::vector<double> times_us(static_cast<std::size_t>(repeat));
  npe::QpStatus status = npe::QpStatus::kInvalidInput;
  for (long r = 0; r < repeat; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    status = solver.solve(p.P, p.q, p.G, p.h);
    const auto t1 = std::chrono::steady_clock::now();
    times_us[static_cast<std::size_t>(r)] =
        std::chrono::duration<double, std::micro>(t1 - t0).count();
  }
  auto mid = times_us.begin() + static_cast<long>(times_us.size() / 2);
  std::nth_element(times_us.begin(), mid, times_us.end());
  double median = *mid;
  if (times_us.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(times_us.begin(), mid));
  }

  // Residuals from the data.
  const Eigen::VectorXd& z = solver.solution();
  const Eigen::VectorXd lambda = solver.multipliers();
  const Eigen::VectorXd slack = p.h - p.G * z;  // >= 0 when feasible
  const double stationarity = (p.P * z + p.q + p.G.transpose() * lambda).lpNorm<Eigen::Infinity>();
  const double primal = p.m > 0 ? std::max(0.0, -slack.minCoeff()) : 0.0;
  const double dual = p.m > 0 ? std::max(0.0, -lambda.minCoeff()) : 0.0;
  const double complementarity = p.m > 0 ? lambda.cwiseProduct(slack).cwiseAbs().maxCoeff() : 0.0;
  const double objective = 0.5 * z.dot(p.P * z) + p.q.dot(z);

  std::printf(
      "{\"status\": \"%s\", \"objective\": %.17g, \"iterations\": %d, \"active_set_size\": %d, "
      "\"solve_us_median\": %.4f, \"kkt\": {\"stationarity\": %.3e, \"primal\": %.3e, "
      "\"dual\": %.3e, \"complementarity\": %.3e}}\n",
      npe::toString(status), objective, solver.info().iterations,
      static_cast<int>(solver.activeSet().size()), median, stationarity, primal, dual,
      complementarity);
  if (status != npe::QpStatus::kOptimal) {
    std::fprintf(stderr, "npe_qp_solve: %s: not solved: %s\n", path.c_str(), npe::toString(status));
    return 1;
  }
  return 0;
}

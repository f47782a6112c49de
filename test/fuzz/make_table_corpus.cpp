// Writes the seed corpus of fuzz_table_file: real table files built from NLP solutions
// with the shipped config (horizon N and a short horizon 1, which makes small files that
// the fuzzer can mutate more effectively), plus truncated copies. The bytes are committed;
// rerun this only when the file format or config changes (from the repository root):
//   g++ -std=c++17 -O2 -DEIGEN_MPL2_ONLY -DNPE_DEFAULT_CONFIG_DIR='"'$PWD/config'"' \
//     -Iinclude -I/usr/include/eigen3 test/fuzz/make_table_corpus.cpp src/core/*.cpp \
//     -lyaml-cpp -lurdfdom_model -lnlopt -o /tmp/make_table_corpus
//   rm test/fuzz/corpus/table/*; /tmp/make_table_corpus test/fuzz/corpus/table
#include "npe_control/core/controller_table.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/table_file.h"

#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>
#include <string>
#include <vector>

namespace npe {
namespace {

Vector12 at(double x, double z) {
  Vector12 s = Vector12::Zero();
  s[kPx] = x;
  s[kPz] = z;
  return s;
}

std::string readAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

void writeAll(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << bytes;
}

// Builds `count` elements at distinct nominal points and saves them to `path`.
bool writeTable(const NpeSettings& settings, int horizon, int count, const std::string& path) {
  const MpcProblem problem(settings, horizon);
  NlpSolver nlp(problem);
  ElementBuilder builder(problem);
  ControllerTable table(problem, 100);
  const Vector12 starts[3] = {at(0, 0), at(0, 1.5), at(1, 1.0)};
  const Eigen::Vector3d targets[3] = {{0, 0, 1.5}, {2, 0, 1.5}, {1, 0, 0.5}};
  for (int i = 0; i < count; ++i) {
    const Eigen::VectorXd refs = problem.constantReference(targets[i % 3], 0.1 * i);
    if (nlp.solve(starts[i % 3], refs, problem.UHover()) != NlpStatus::kSolved) {
      std::cerr << path << ": NLP failed for element " << i << "\n";
      return false;
    }
    auto e = std::make_unique<TableElement>();
    BuildInfo info;
    if (!builder.build(starts[i % 3], refs, Vector6::Zero(), nlp.solution(), *e, info)) {
      std::cerr << path << ": build failed: " << toString(info.status) << "\n";
      return false;
    }
    table.insert(std::move(e), 1.0 + i);
  }
  std::string error;
  if (!saveTable(path, table, problem, &error)) {
    std::cerr << error << "\n";
    return false;
  }
  std::cout << path << ": " << count << " elements, " << readAll(path).size() << " bytes\n";
  return true;
}

}  // namespace
}  // namespace npe

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: make_table_corpus <out_dir>\n";
    return 2;
  }
  const std::string dir = argv[1];
  const npe::NpeSettings settings = npe::loadSettings(npe::defaultConfigPath());
  const int n = settings.model.horizon;
  bool ok = npe::writeTable(settings, n, 0, dir + "/n10_empty.bin") &&
            npe::writeTable(settings, n, 1, dir + "/n10_one.bin") &&
            npe::writeTable(settings, 1, 0, dir + "/n1_empty.bin") &&
            npe::writeTable(settings, 1, 1, dir + "/n1_one.bin") &&
            npe::writeTable(settings, 1, 3, dir + "/n1_three.bin");
  if (!ok) return 1;
  // Truncated copies: inside the header, inside an element, and just the checksum missing.
  const std::string one = npe::readAll(dir + "/n1_one.bin");
  npe::writeAll(dir + "/n1_one_trunc_header.bin", one.substr(0, 30));
  npe::writeAll(dir + "/n1_one_trunc_half.bin", one.substr(0, one.size() / 2));
  npe::writeAll(dir + "/n1_one_trunc_checksum.bin", one.substr(0, one.size() - 8));
  const std::string big = npe::readAll(dir + "/n10_one.bin");
  npe::writeAll(dir + "/n10_one_trunc_third.bin", big.substr(0, big.size() / 3));
  return 0;
}

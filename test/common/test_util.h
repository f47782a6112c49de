/// @file test_util.h
/// Helpers shared by the unit tests: the shipped configuration and simple states.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

#include <fstream>
#include <iterator>
#include <string>

namespace npe {
namespace test {

/// The shipped config/npe.yaml of this source tree (NPE_SOURCE_DIR is a compile definition).
const std::string kConfig = std::string(NPE_SOURCE_DIR) + "/config/npe.yaml";

/// The shipped settings, loaded once.
inline const NpeSettings& shipped() {
  static const NpeSettings s = loadSettings(kConfig);
  return s;
}

/// At rest and level at position p with the given yaw.
inline Vector12 hoverState(const Eigen::Vector3d& p, double yaw) {
  Vector12 x = Vector12::Zero();
  x.segment<3>(kPx) = p;
  x[kYaw] = yaw;
  return x;
}

/// The whole file as bytes ("" if it cannot be read).
inline std::string readFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

/// Replaces the file with `bytes`.
inline void writeFile(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << bytes;
}

}  // namespace test
}  // namespace npe

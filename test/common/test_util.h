/// @file test_util.h
/// Helpers shared by the unit tests: the shipped configuration and simple states.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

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

}  // namespace test
}  // namespace npe

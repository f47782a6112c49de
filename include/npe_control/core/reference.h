/// @file reference.h
/// The reference as the controllers see it: a point at a time, from any source, and the N
/// samples r1..rN at t + k dt that every controller is given (paper eq. 1). The node's
/// received references (ReferenceSamples) and the simulator's scenario references
/// (sim/scenario.h) are both sources, sampled over the horizon by the one sampleHorizon().
/// ROS-free.
#pragma once

#include "npe_control/core/model.h"

#include <Eigen/Core>

#include <array>

namespace npe {

/// The reference at one time: what the controllers track (roll, pitch, rates: 0).
struct ReferencePoint {
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();    ///< [m] world
  Eigen::Vector3d velocity_mps = Eigen::Vector3d::Zero();  ///< [m/s] world
  double yaw_rad = 0.0;                                    ///< [rad] in (-pi, pi]
};

/// Something the reference can be sampled from at any time on its own clock. sample() runs
/// on the 200 Hz thread: implementations never allocate, lock or throw.
class ReferenceSource {
 public:
  virtual ~ReferenceSource() = default;
  /// The reference at time t_s [s] (any t, also before the first or after the last sample).
  virtual ReferencePoint sample(double t_s) const = 0;
};

/// The controllers' references r1..rN at t_s + k dt_s, k = 1..N (N = refs.size() / 12):
/// position, velocity and yaw of source.sample(), roll, pitch and rates 0. The first sample
/// is one step ahead because x1, the first predicted state it is compared with, is.
/// Real-time safe: no allocation (refs must have 12 N entries).
void sampleHorizon(const ReferenceSource& source, double t_s, double dt_s,
                   Eigen::Ref<Eigen::VectorXd> refs);

/// A reference as received: up to kMaxPoints samples at absolute times (the node's
/// trajectory and setpoint messages, node/conversions.h). Plain fixed-size data, so copying
/// it never allocates (it travels through a RealtimeBuffer).
struct ReferenceSamples final : ReferenceSource {
  static constexpr int kMaxPoints = 64;
  int count = 0;         ///< 0 = no reference yet
  double stamp_s = 0.0;  ///< [s] header stamp of the message they came from (0: none given)
  std::array<double, kMaxPoints> time_s;  ///< absolute times [s], non-decreasing
  std::array<Eigen::Vector3d, kMaxPoints> position_m;
  std::array<Eigen::Vector3d, kMaxPoints> velocity_mps;
  std::array<double, kMaxPoints> yaw_rad;  ///< unwrapped along the samples

  /// Position and yaw linearly interpolated between the samples around t_s, clamped to
  /// the first / last sample outside them; the velocity likewise, except that a single
  /// sample is a setpoint (velocity 0). Yaw wrapped to (-pi, pi]. count == 0: the origin.
  ReferencePoint sample(double t_s) const override;
};

}  // namespace npe

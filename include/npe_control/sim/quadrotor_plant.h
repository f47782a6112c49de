/// @file quadrotor_plant.h
/// The simulated quadrotor: one free rigid body in Simbody with four lagged, saturated
/// rotors, linear drag in wind, a ground plane z = 0, and noisy odometry. ROS-free; the
/// Simbody headers stay in the .cpp.
#pragma once

#include "npe_control/core/vehicle.h"
#include "npe_control/sim/scenario.h"

#include <Eigen/Core>

#include <cstdint>
#include <memory>

namespace npe {

/// Simulated plant. Physics:
/// - rigid body: mass = URDF mass * mass_scale, inertia = URDF inertia * inertia_scale,
///   CoM at the body origin, gravity g along world -z (Simbody MobilizedBody::Free);
/// - rotors: the commanded wrench u = [F tau_x tau_y tau_z] (body frame, thrust along
///   body +z) is mapped to rotor thrusts f_c = M^-1 u (M = allocationMatrix()), each
///   clipped to [0, rotor_max_thrust]; each rotor follows its command with a first-order
///   lag, solved exactly over a step (f(t) = f_c + (f_0 - f_c) exp(-t / T)); the body gets
///   the wrench M f(t) of the actual thrusts;
/// - drag: F = -drag .* (v - wind), world axes, at the CoM;
/// - external wrench: a force (world axes, at the CoM) and a torque (body axes), constant
///   until changed (SimSettings::external_force_n / external_torque_nm from t = 0, then
///   setExternalWrench()): the disturbance a disturbance observer should find;
/// - ground z = 0: four feet at the rotors' (x, y) in the body plane z_B = 0, each a
///   one-sided spring-damper (normal force >= 0: no sticking) with a viscous friction
///   bounded by the Coulomb cone. At rest the body sinks m g / ground_stiffness
///   (about 0.33 mm by default) below z = 0;
/// - integration: fixed-step classical RK4 on Simbody's state (q: quaternion + position,
///   u: angular + linear velocity; Simbody realises the accelerations), quaternion
///   re-normalised after each RK4 step. step(dt) takes ceil(dt / h) equal substeps with
///   h <= integrator_step in flight, and h <= the contact's stability limit (about 1.25 ms
///   by default) whenever a foot could reach the ground within the step. Bit-for-bit
///   repeatable for equal seed and inputs.
///
/// Thread safety: not thread-safe; one thread owns the plant. step() never throws.
class QuadrotorPlant {
 public:
  using State = Eigen::Matrix<double, 12, 1>;  ///< [p v xi w] (doc/formulation.md "Model")

  /// Builds the Simbody system. Throws std::invalid_argument on invalid vehicle parameters
  /// (non-positive mass, singular allocation) and ConfigError on invalid settings.
  /// The plant starts reset at the origin, yaw 0, on the ground.
  QuadrotorPlant(const VehicleParams& vehicle, const SimSettings& settings, std::uint64_t seed = 0);
  ~QuadrotorPlant();
  QuadrotorPlant(QuadrotorPlant&&) noexcept;
  QuadrotorPlant& operator=(QuadrotorPlant&&) noexcept;
  QuadrotorPlant(const QuadrotorPlant&) = delete;
  QuadrotorPlant& operator=(const QuadrotorPlant&) = delete;

  /// At rest at `position_m` [m] (z >= 0 expected) with yaw `yaw_rad`, level, rotors
  /// stopped, time 0, the noise generator re-seeded (so runs after reset() repeat).
  void reset(const Eigen::Vector3d& position_m, double yaw_rad);
  /// Like reset() but from a full state x (doc/formulation.md "Model") and the rotors' current
  /// thrusts [N] (e.g. hover thrust each, to start in flight with motor lag).
  void resetState(const State& x, const Eigen::Vector4d& rotor_thrusts_n = Eigen::Vector4d::Zero());
  /// A scenario's start: above 1 cm a hover there (level, at rest, each rotor at a quarter of
  /// the weight, so that the flight does not begin with a fall), else reset() on the ground.
  void resetToStart(const Scenario& scenario);

  /// Sets the external wrench applied, in addition to rotors, drag, gravity and ground, from
  /// the next step() on: force [N] in world axes at the CoM, torque [N m] in body axes.
  /// Non-finite entries are treated as 0. reset() and resetState() keep it. Never throws.
  void setExternalWrench(const Eigen::Vector3d& force_world_n,
                         const Eigen::Vector3d& torque_body_nm);
  /// The external wrench set now: force [N] (world), torque [N m] (body).
  Eigen::Vector3d externalForce() const;
  Eigen::Vector3d externalTorque() const;

  /// Advances `dt_s` seconds [s] with the commanded body wrench held constant
  /// [N, N m, N m, N m]. Non-finite command entries are treated as 0; dt_s <= 0 or
  /// non-finite does nothing. Never throws; if the simulation fails (e.g. a non-finite
  /// state), failed() becomes true and further steps do nothing.
  void step(const Eigen::Vector4d& commanded_wrench, double dt_s);

  /// True state: world position [m], world velocity [m/s], ZYX Euler roll, pitch, yaw
  /// [rad] (yaw in (-pi, pi], pitch in [-pi/2, pi/2]), body angular velocity [rad/s].
  State state() const;
  /// state() plus the Gaussian noise of SimSettings::odometry_noise, drawn once per step()
  /// and reset() (so repeated calls return the same value). Yaw wrapped to (-pi, pi].
  State odometry() const;
  /// Wrench [F tau_x tau_y tau_z] produced now by the actual (lagged, saturated) rotor
  /// thrusts: allocationMatrix() * rotorThrusts(). Body frame.
  Eigen::Vector4d appliedWrench() const;
  /// Current thrusts of rotors 0..3 [N], each in [0, rotor_max_thrust].
  Eigen::Vector4d rotorThrusts() const;
  /// Rotor thrusts [N] the last command asked for after clipping to [0, rotor_max_thrust].
  Eigen::Vector4d commandedThrusts() const;
  /// Simulated time since the last reset [s].
  double time() const;
  /// True when a foot touches the ground (z_foot < 0).
  bool inContact() const;
  /// True after a failed step (state no longer meaningful until reset).
  bool failed() const;
  /// The internal fixed RK4 step used by the last step() [s].
  double internalStep() const;
  /// Allocation matrix M of the vehicle: wrench = M * thrusts.
  const Eigen::Matrix4d& allocation() const;
  /// Mass [kg] and inertia [kg m^2] of the simulated body (after the scales).
  double mass() const;
  const Eigen::Matrix3d& inertia() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace npe

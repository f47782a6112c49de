/// @file vehicle.h
/// Physical parameters of the quadrotor, read from a URDF with urdfdom.
#pragma once

#include <Eigen/Core>

#include <array>
#include <string>

namespace npe {

/// Rigid-body and rotor geometry of the vehicle (paper eq. 14: m, J; plus the arms).
struct VehicleParams {
  double mass_kg = 0.0;                                    ///< total mass (> 0)
  Eigen::Matrix3d inertia_kgm2 = Eigen::Matrix3d::Zero();  ///< about the CoM, body axes (SPD)
  /// Rotor centres in the body frame [m], from the rotor joints' origins (rotor_0 .. rotor_3).
  std::array<Eigen::Vector3d, 4> rotor_position_m;
  /// Spin direction of each rotor: +1 counter-clockwise seen from above (joint axis +z),
  /// -1 clockwise (axis -z). A rotor's drag moment about body z is -spin * kappa * thrust.
  std::array<int, 4> rotor_spin{{1, -1, 1, -1}};
  /// Maximum thrust of one rotor [N], from the rotor joint's <limit effort>.
  double rotor_max_thrust_n = 0.0;
  /// Rotor drag-moment to thrust ratio kappa [m], from the rotor joint's <dynamics friction>.
  double rotor_moment_coefficient_m = 0.0;
  std::string urdf_path;  ///< where the parameters came from (for messages and signatures)
};

/// Read the vehicle from a URDF file. Expects a link `base_link` with <inertial> and four
/// links `rotor_0` .. `rotor_3`, each the child of a continuous joint whose parent is
/// `base_link`. Throws std::runtime_error with a one-line reason on a missing file, link
/// or joint, or a non-positive mass or inertia (setup time only, never in the loop).
VehicleParams loadVehicleFromUrdf(const std::string& urdf_path);

/// Same as loadVehicleFromUrdf() but from the URDF's XML text (e.g. robot_description).
VehicleParams parseVehicleUrdf(const std::string& urdf_xml, const std::string& origin_name);

/// Allocation matrix M with [F tau_x tau_y tau_z]' = M * [f0 f1 f2 f3]' (rotor thrusts [N]).
Eigen::Matrix4d allocationMatrix(const VehicleParams& vehicle);

}  // namespace npe

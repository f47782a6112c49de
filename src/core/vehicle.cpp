#include "npe_control/core/vehicle.h"

#include "npe_control/core/file_util.h"

#include <urdf_parser/urdf_parser.h>

#include <Eigen/Eigenvalues>

#include <cmath>
#include <stdexcept>

namespace npe {
namespace {

[[noreturn]] void fail(const std::string& origin, const std::string& what) {
  throw std::runtime_error(origin + ": " + what);
}

}  // namespace

VehicleParams parseVehicleUrdf(const std::string& urdf_xml, const std::string& origin) {
  urdf::ModelInterfaceSharedPtr model = urdf::parseURDF(urdf_xml);
  if (!model) fail(origin, "not a valid URDF (urdfdom could not parse it)");

  VehicleParams v;
  v.urdf_path = origin;
  urdf::LinkConstSharedPtr base = model->getLink("base_link");
  if (!base) fail(origin, "missing link 'base_link'");
  if (!base->inertial) fail(origin, "link 'base_link' has no <inertial>");
  v.mass_kg = base->inertial->mass;
  if (!(v.mass_kg > 0.0) || !std::isfinite(v.mass_kg))
    fail(origin, "base_link mass must be > 0 (got " + std::to_string(v.mass_kg) + ")");
  const auto& in = *base->inertial;
  v.inertia_kgm2 << in.ixx, in.ixy, in.ixz, in.ixy, in.iyy, in.iyz, in.ixz, in.iyz, in.izz;
  if (!v.inertia_kgm2.allFinite()) fail(origin, "base_link inertia is not finite");
  const double min_eig =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(v.inertia_kgm2).eigenvalues().minCoeff();
  if (!(min_eig > 0.0)) fail(origin, "base_link inertia must be positive definite");
  const auto& io = in.origin;
  if (io.position.x != 0.0 || io.position.y != 0.0 || io.position.z != 0.0)
    fail(origin, "base_link <inertial> origin must be at the link origin (the CoM)");

  double max_thrust = -1.0, kappa = -1.0;
  for (int i = 0; i < 4; ++i) {
    const std::string name = "rotor_" + std::to_string(i);
    urdf::LinkConstSharedPtr link = model->getLink(name);
    if (!link) fail(origin, "missing link '" + name + "'");
    urdf::JointConstSharedPtr joint = link->parent_joint;
    if (!joint || joint->parent_link_name != "base_link")
      fail(origin, "link '" + name + "' must be attached to base_link by a joint");
    if (joint->type != urdf::Joint::CONTINUOUS)
      fail(origin, "joint '" + joint->name + "' must be continuous");
    const auto& p = joint->parent_to_joint_origin_transform.position;
    v.rotor_position_m[i] = Eigen::Vector3d(p.x, p.y, p.z);
    if (std::fabs(joint->axis.x) > 1e-9 || std::fabs(joint->axis.y) > 1e-9 ||
        std::fabs(std::fabs(joint->axis.z) - 1.0) > 1e-9)
      fail(origin, "joint '" + joint->name + "' axis must be 0 0 1 or 0 0 -1");
    v.rotor_spin[i] = joint->axis.z > 0 ? 1 : -1;
    if (!joint->limits || !(joint->limits->effort > 0.0))
      fail(origin, "joint '" + joint->name + "' needs <limit effort> = max rotor thrust > 0 [N]");
    if (!joint->dynamics || !(joint->dynamics->friction > 0.0))
      fail(origin, "joint '" + joint->name +
                       "' needs <dynamics friction> = rotor moment coefficient > 0 [m]");
    if (i == 0) {
      max_thrust = joint->limits->effort;
      kappa = joint->dynamics->friction;
    } else if (joint->limits->effort != max_thrust || joint->dynamics->friction != kappa) {
      fail(origin, "all rotor joints must have the same <limit effort> and <dynamics friction>");
    }
  }
  v.rotor_max_thrust_n = max_thrust;
  v.rotor_moment_coefficient_m = kappa;
  if (allocationMatrix(v).fullPivLu().rank() < 4)
    fail(origin, "rotor geometry gives a singular allocation matrix");
  return v;
}

VehicleParams loadVehicleFromUrdf(const std::string& urdf_path) {
  std::string text, why;
  if (!readRegularFile(urdf_path, kMaxTextFileBytes, &text, &why, "URDF file"))
    fail(urdf_path, why);
  return parseVehicleUrdf(text, urdf_path);
}

Eigen::Matrix4d allocationMatrix(const VehicleParams& v) {
  // Thrust f_i along body +z at r_i: moment r_i x (0,0,f_i) = (y_i f_i, -x_i f_i, 0), plus
  // the rotor's drag moment about z, opposite to its spin.
  Eigen::Matrix4d m;
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d& r = v.rotor_position_m[i];
    m(0, i) = 1.0;
    m(1, i) = r.y();
    m(2, i) = -r.x();
    m(3, i) = -v.rotor_spin[i] * v.rotor_moment_coefficient_m;
  }
  return m;
}

}  // namespace npe

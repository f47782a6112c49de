#include "npe_control/sim/quadrotor_plant.h"

#include "npe_control/core/model.h"
#include "npe_control/core/yaml_util.h"

// Simbody's headers are not clean under -Wall -Wextra (deprecated std::iterator, ignored
// qualifiers); keep the build log about our code.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#pragma GCC diagnostic ignored "-Wignored-qualifiers"
#pragma GCC diagnostic ignored "-Wextra"
#include <Simbody.h>
#pragma GCC diagnostic pop

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>

namespace npe {
namespace {

/// What the force element reads: rotor thrust profile over the current step, drag, wind,
/// the injected external wrench and the ground model. Owned by the plant; the force element
/// keeps a pointer.
struct ForceModel {
  Eigen::Matrix4d allocation = Eigen::Matrix4d::Zero();
  double tau_s = 0.0;                                        // motor time constant
  double step_start_time_s = 0.0;                            // when thrust_start_n held
  Eigen::Vector4d thrust_start_n = Eigen::Vector4d::Zero();  // rotor thrusts at step start
  Eigen::Vector4d thrust_cmd_n = Eigen::Vector4d::Zero();    // clipped commands
  Eigen::Vector3d drag_nspm = Eigen::Vector3d::Zero();
  Eigen::Vector3d wind_mps = Eigen::Vector3d::Zero();
  Eigen::Vector3d external_force_n = Eigen::Vector3d::Zero();    // world frame
  Eigen::Vector3d external_torque_nm = Eigen::Vector3d::Zero();  // body frame
  std::array<SimTK::Vec3, 4> feet_b;                             // foot stations, body frame
  double foot_stiffness_npm = 0.0;
  double foot_damping_nspm = 0.0;
  double foot_tangent_damping_nspm = 0.0;
  double friction = 0.0;

  /// Exact solution of the first-order lag with the command held since step start.
  Eigen::Vector4d thrustsAt(double t) const {
    if (tau_s <= 0.0) return thrust_cmd_n;
    const double decay = std::exp(-std::max(0.0, t - step_start_time_s) / tau_s);
    return thrust_cmd_n + (thrust_start_n - thrust_cmd_n) * decay;
  }
};

/// Rotors, drag and ground contact as one Simbody force element on the vehicle body.
class VehicleForce : public SimTK::Force::Custom::Implementation {
 public:
  VehicleForce(const SimTK::MobilizedBody& body, const ForceModel* model)
      : body_(body), model_(model) {}

  void calcForce(const SimTK::State& s, SimTK::Vector_<SimTK::SpatialVec>& body_forces,
                 SimTK::Vector_<SimTK::Vec3>& /*particle_forces*/,
                 SimTK::Vector& /*mobility_forces*/) const override {
    using SimTK::Vec3;
    const ForceModel& m = *model_;
    const SimTK::Transform& x_gb = body_.getBodyTransform(s);
    const SimTK::SpatialVec& v_gb = body_.getBodyVelocity(s);
    const SimTK::Rotation& r_gb = x_gb.R();

    // Rotor wrench, body frame -> ground.
    const Eigen::Vector4d wrench = m.allocation * m.thrustsAt(s.getTime());
    Vec3 force_g = r_gb * Vec3(0.0, 0.0, wrench[0]);
    Vec3 torque_g = r_gb * Vec3(wrench[1], wrench[2], wrench[3]);

    // Injected external wrench: force in world axes at the CoM, torque in body axes.
    const Eigen::Vector3d& fe = m.external_force_n;
    const Eigen::Vector3d& te = m.external_torque_nm;
    force_g += Vec3(fe[0], fe[1], fe[2]);
    torque_g += r_gb * Vec3(te[0], te[1], te[2]);

    // Linear drag on the air-relative velocity, world axes.
    const Vec3& v = v_gb[1];
    for (int i = 0; i < 3; ++i) force_g[i] -= m.drag_nspm[i] * (v[i] - m.wind_mps[i]);

    // Ground: one-sided spring-damper per foot, friction = viscous within the Coulomb cone.
    for (const Vec3& foot_b : m.feet_b) {
      const Vec3 r_g = r_gb * foot_b;
      const double z = x_gb.p()[2] + r_g[2];
      if (z >= 0.0) continue;
      const Vec3 vel = v + v_gb[0] % r_g;
      const double normal = std::max(0.0, -m.foot_stiffness_npm * z - m.foot_damping_nspm * vel[2]);
      double fx = -m.foot_tangent_damping_nspm * vel[0];
      double fy = -m.foot_tangent_damping_nspm * vel[1];
      const double ft = std::sqrt(fx * fx + fy * fy);
      const double limit = m.friction * normal;
      if (ft > limit) {
        const double scale = ft > 0.0 ? limit / ft : 0.0;
        fx *= scale;
        fy *= scale;
      }
      const Vec3 f(fx, fy, normal);
      force_g += f;
      torque_g += r_g % f;
    }
    body_.applyBodyForce(s, SimTK::SpatialVec(torque_g, force_g), body_forces);
  }

  SimTK::Real calcPotentialEnergy(const SimTK::State&) const override { return 0.0; }

 private:
  SimTK::MobilizedBody body_;
  const ForceModel* model_;
};

}  // namespace

struct QuadrotorPlant::Impl {
  VehicleParams vehicle;
  SimSettings settings;
  std::uint64_t seed = 0;
  double mass_kg = 0.0;
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Identity();
  Eigen::Matrix4d allocation_inv = Eigen::Matrix4d::Identity();
  double h_flight_s = 1e-3;   // RK4 step bound away from the ground
  double h_contact_s = 1e-3;  // RK4 step bound when a foot may touch during the step
  double h_used_s = 1e-3;
  double foot_radius_m = 0.0;

  ForceModel force_model;
  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter{system};
  SimTK::GeneralForceSubsystem forces{system};
  SimTK::MobilizedBody::Free body;
  SimTK::State state;

  std::mt19937_64 rng;
  State noise = State::Zero();
  bool failed = false;

  // RK4 work vectors (sized once).
  SimTK::Vector y0, k1, k2, k3, k4, ytmp;

  Impl(const VehicleParams& v, const SimSettings& s, std::uint64_t sd)
      : vehicle(v), settings(s), seed(sd) {
    settings.validate();
    if (!(v.mass_kg > 0.0) || !std::isfinite(v.mass_kg))
      throw std::invalid_argument("QuadrotorPlant: vehicle mass must be > 0");
    if (!(v.rotor_max_thrust_n > 0.0))
      throw std::invalid_argument("QuadrotorPlant: rotor max thrust must be > 0");
    mass_kg = v.mass_kg * s.mass_scale;
    inertia = v.inertia_kgm2 * s.inertia_scale;
    inertia = 0.5 * (inertia + inertia.transpose());
    Eigen::LLT<Eigen::Matrix3d> llt(inertia);
    if (llt.info() != Eigen::Success)
      throw std::invalid_argument("QuadrotorPlant: inertia must be symmetric positive definite");

    force_model.allocation = allocationMatrix(v);
    Eigen::FullPivLU<Eigen::Matrix4d> lu(force_model.allocation);
    if (lu.rank() < 4) throw std::invalid_argument("QuadrotorPlant: singular allocation matrix");
    allocation_inv = lu.inverse();

    force_model.tau_s = s.motor_time_constant_s;
    force_model.drag_nspm = s.drag_nspm;
    force_model.wind_mps = s.wind_mps;
    force_model.external_force_n = s.external_force_n;
    force_model.external_torque_nm = s.external_torque_nm;
    force_model.friction = s.ground_friction;
    double arm2_x = 0.0, arm2_y = 0.0, arm2_z = 0.0;
    for (int i = 0; i < 4; ++i) {
      const Eigen::Vector3d& r = v.rotor_position_m[i];
      force_model.feet_b[i] = SimTK::Vec3(r.x(), r.y(), 0.0);
      arm2_x += r.y() * r.y();  // about x: lever y
      arm2_y += r.x() * r.x();
      arm2_z += r.x() * r.x() + r.y() * r.y();
    }
    const double k_total = s.ground_stiffness_npm;
    const double c_total = 2.0 * s.ground_damping_ratio * std::sqrt(k_total * mass_kg);
    force_model.foot_stiffness_npm = k_total / 4.0;
    force_model.foot_damping_nspm = c_total / 4.0;
    force_model.foot_tangent_damping_nspm = c_total / 4.0;

    // RK4 is stable for |h lambda| up to about 2.8; keep h |lambda|max <= 1.2 for every
    // contact mode (vertical, roll, pitch, sliding, yaw) and the drag.
    const double kf = force_model.foot_stiffness_npm, cf = force_model.foot_damping_nspm;
    auto rate = [](double k, double c, double inertia_like) {
      return c / inertia_like + std::sqrt(k / inertia_like);
    };
    double lambda = rate(k_total, c_total, mass_kg);
    lambda = std::max(lambda, rate(kf * arm2_x, cf * arm2_x, inertia(0, 0)));
    lambda = std::max(lambda, rate(kf * arm2_y, cf * arm2_y, inertia(1, 1)));
    lambda = std::max(lambda, rate(0.0, 4.0 * cf, mass_kg));
    lambda = std::max(lambda, rate(0.0, cf * arm2_z, inertia(2, 2)));
    lambda = std::max(lambda, s.drag_nspm.maxCoeff() / mass_kg);
    h_flight_s =
        std::min(s.integrator_step_s, 1.2 / std::max(1e-9, s.drag_nspm.maxCoeff() / mass_kg));
    h_contact_s = std::min(s.integrator_step_s, 1.2 / lambda);
    h_used_s = h_contact_s;
    foot_radius_m = 0.0;
    for (int i = 0; i < 4; ++i)
      foot_radius_m = std::max(foot_radius_m, v.rotor_position_m[i].head<2>().norm());

    // Simbody system: one free body, gravity, and the vehicle force element.
    const SimTK::Inertia j(SimTK::Vec3(inertia(0, 0), inertia(1, 1), inertia(2, 2)),
                           SimTK::Vec3(inertia(0, 1), inertia(0, 2), inertia(1, 2)));
    SimTK::Body::Rigid rigid(SimTK::MassProperties(mass_kg, SimTK::Vec3(0), j));
    body =
        SimTK::MobilizedBody::Free(matter.Ground(), SimTK::Transform(), rigid, SimTK::Transform());
    SimTK::Force::UniformGravity gravity(forces, matter, SimTK::Vec3(0, 0, -s.gravity_mps2));
    (void)gravity;
    SimTK::Force::Custom vehicle_force(forces, new VehicleForce(body, &force_model));
    (void)vehicle_force;
    system.realizeTopology();
    state = system.getDefaultState();
    system.realizeModel(state);
    const int ny = state.getNY();
    y0.resize(ny);
    k1.resize(ny);
    k2.resize(ny);
    k3.resize(ny);
    k4.resize(ny);
    ytmp.resize(ny);
  }

  void setState(const State& x, const Eigen::Vector4d& thrusts) {
    const Eigen::Matrix3d r = npe::rotationFromEuler(x[6], x[7], x[8]);
    SimTK::Mat33 m;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) m(i, j) = r(i, j);
    const SimTK::Rotation rot(m);  // re-orthonormalised by Simbody
    system.realize(state, SimTK::Stage::Instance);
    state.updTime() = 0.0;
    body.setQToFitTransform(state, SimTK::Transform(rot, SimTK::Vec3(x[0], x[1], x[2])));
    const Eigen::Vector3d w_world = r * x.segment<3>(9);
    body.setUToFitVelocity(state, SimTK::SpatialVec(SimTK::Vec3(w_world[0], w_world[1], w_world[2]),
                                                    SimTK::Vec3(x[3], x[4], x[5])));
    for (int i = 0; i < 4; ++i)
      force_model.thrust_start_n[i] = std::clamp(thrusts[i], 0.0, vehicle.rotor_max_thrust_n);
    force_model.thrust_cmd_n = force_model.thrust_start_n;
    force_model.step_start_time_s = 0.0;
    failed = false;
    rng.seed(seed);
    system.realize(state, SimTK::Stage::Velocity);
    drawNoise();
  }

  void drawNoise() {
    const OdometryNoise& n = settings.odometry_noise;
    const double sd[4] = {n.position_m, n.velocity_mps, n.attitude_rad, n.rate_radps};
    std::normal_distribution<double> normal(0.0, 1.0);
    for (int i = 0; i < 12; ++i) {
      // Always draw, so the stream does not depend on which std devs are zero.
      const double z = normal(rng);
      noise[i] = sd[i / 3] * z;
    }
  }

  /// y' at (t, y): Simbody realises the system through accelerations.
  void derivative(double t, const SimTK::Vector& y, SimTK::Vector& ydot) {
    state.updTime() = t;
    state.updY() = y;
    system.realize(state, SimTK::Stage::Acceleration);
    ydot = state.getYDot();
  }

  void rk4(double h) {
    const double t0 = state.getTime();
    y0 = state.getY();
    derivative(t0, y0, k1);
    ytmp = y0 + (0.5 * h) * k1;
    derivative(t0 + 0.5 * h, ytmp, k2);
    ytmp = y0 + (0.5 * h) * k2;
    derivative(t0 + 0.5 * h, ytmp, k3);
    ytmp = y0 + h * k3;
    derivative(t0 + h, ytmp, k4);
    ytmp = y0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    state.updTime() = t0 + h;
    state.updY() = ytmp;
    system.realize(state, SimTK::Stage::Time);
    matter.normalizeQuaternions(state);
  }

  bool footMayTouchWithin(double dt) const {
    const SimTK::Transform& x = body.getBodyTransform(state);
    const SimTK::SpatialVec& vel = body.getBodyVelocity(state);
    double lowest = std::numeric_limits<double>::infinity();
    for (const SimTK::Vec3& foot : force_model.feet_b) lowest = std::min(lowest, (x * foot)[2]);
    // Downward travel bound: velocity, free fall (plus a downward external force), rotation
    // of the feet, plus a margin.
    const double fall_mps2 =
        settings.gravity_mps2 + std::max(0.0, -force_model.external_force_n[2]) / mass_kg;
    const double travel = std::max(0.0, -vel[1][2]) * dt + 0.5 * fall_mps2 * dt * dt +
                          foot_radius_m * vel[0].norm() * dt + 0.01;
    return lowest <= travel;
  }

  State trueState() const {
    State x;
    const SimTK::Transform& xf = body.getBodyTransform(state);
    const SimTK::SpatialVec& vel = body.getBodyVelocity(state);
    const SimTK::Rotation& r = xf.R();
    Eigen::Matrix3d re;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) re(i, j) = r[i][j];
    for (int i = 0; i < 3; ++i) {
      x[i] = xf.p()[i];
      x[3 + i] = vel[1][i];
    }
    // ZYX Euler angles of R = Rz(yaw) Ry(pitch) Rx(roll).
    x[6] = std::atan2(re(2, 1), re(2, 2));
    x[7] = std::asin(std::clamp(-re(2, 0), -1.0, 1.0));
    x[8] = std::atan2(re(1, 0), re(0, 0));
    const Eigen::Vector3d w_world(vel[0][0], vel[0][1], vel[0][2]);
    x.segment<3>(9) = re.transpose() * w_world;
    return x;
  }
};

QuadrotorPlant::QuadrotorPlant(const VehicleParams& vehicle, const SimSettings& settings,
                               std::uint64_t seed)
    : impl_(std::make_unique<Impl>(vehicle, settings, seed)) {
  reset(Eigen::Vector3d::Zero(), 0.0);
}

QuadrotorPlant::~QuadrotorPlant() = default;
QuadrotorPlant::QuadrotorPlant(QuadrotorPlant&&) noexcept = default;
QuadrotorPlant& QuadrotorPlant::operator=(QuadrotorPlant&&) noexcept = default;

void QuadrotorPlant::reset(const Eigen::Vector3d& position_m, double yaw_rad) {
  State x = State::Zero();
  x.head<3>() = position_m;
  x[8] = yaw_rad;
  resetState(x, Eigen::Vector4d::Zero());
}

void QuadrotorPlant::resetState(const State& x, const Eigen::Vector4d& rotor_thrusts_n) {
  impl_->setState(x, rotor_thrusts_n);
}

void QuadrotorPlant::resetToStart(const Scenario& scenario) {
  constexpr double kAirborneStartM = 0.01;
  if (!(scenario.start_position_m.z() > kAirborneStartM)) {
    reset(scenario.start_position_m, scenario.start_yaw_rad);
    return;
  }
  State x = State::Zero();
  x.head<3>() = scenario.start_position_m;
  x[8] = scenario.start_yaw_rad;
  resetState(x, Eigen::Vector4d::Constant(mass() * impl_->settings.gravity_mps2 / 4));
}

void QuadrotorPlant::step(const Eigen::Vector4d& commanded_wrench, double dt_s) {
  Impl& m = *impl_;
  if (m.failed || !std::isfinite(dt_s) || dt_s <= 0.0) return;
  Eigen::Vector4d u = commanded_wrench;
  for (int i = 0; i < 4; ++i)
    if (!std::isfinite(u[i])) u[i] = 0.0;
  ForceModel& fm = m.force_model;
  const Eigen::Vector4d wanted = m.allocation_inv * u;
  for (int i = 0; i < 4; ++i)
    fm.thrust_cmd_n[i] = std::clamp(wanted[i], 0.0, m.vehicle.rotor_max_thrust_n);
  // thrust_start_n / step_start_time_s were set at the end of the last step (or reset).
  const double t_start = m.state.getTime();

  // The contact is stiff; flight is not. Use the small step only if a foot might reach the
  // ground within this step (conservative bound on how far a foot can move down).
  const double h_max = m.footMayTouchWithin(dt_s) ? m.h_contact_s : m.h_flight_s;
  const int n = std::max(1, static_cast<int>(std::ceil(dt_s / h_max - 1e-9)));
  const double h = dt_s / n;
  m.h_used_s = h;
  try {
    for (int i = 0; i < n; ++i) m.rk4(h);
    // Land exactly on t_start + dt (n additions of h may differ in the last bit).
    m.state.updTime() = t_start + dt_s;
    m.system.realize(m.state, SimTK::Stage::Velocity);
    // Rotor thrusts at the end of the step start the next one.
    fm.thrust_start_n = fm.thrustsAt(m.state.getTime());
    fm.step_start_time_s = m.state.getTime();
    const SimTK::Vector& y = m.state.getY();
    for (int i = 0; i < y.size(); ++i)
      if (!std::isfinite(y[i])) m.failed = true;
  } catch (const std::exception&) {
    m.failed = true;
  }
  m.drawNoise();
}

QuadrotorPlant::State QuadrotorPlant::state() const { return impl_->trueState(); }

QuadrotorPlant::State QuadrotorPlant::odometry() const {
  State x = impl_->trueState() + impl_->noise;
  if (!(x[8] > -M_PI && x[8] <= M_PI)) x[8] = wrapAngle(x[8]);  // in range: keep bit-exact
  return x;
}

void QuadrotorPlant::setExternalWrench(const Eigen::Vector3d& force_world_n,
                                       const Eigen::Vector3d& torque_body_nm) {
  ForceModel& fm = impl_->force_model;
  for (int i = 0; i < 3; ++i) {
    fm.external_force_n[i] = std::isfinite(force_world_n[i]) ? force_world_n[i] : 0.0;
    fm.external_torque_nm[i] = std::isfinite(torque_body_nm[i]) ? torque_body_nm[i] : 0.0;
  }
}

Eigen::Vector3d QuadrotorPlant::externalForce() const {
  return impl_->force_model.external_force_n;
}

Eigen::Vector3d QuadrotorPlant::externalTorque() const {
  return impl_->force_model.external_torque_nm;
}

Eigen::Vector4d QuadrotorPlant::appliedWrench() const {
  return impl_->force_model.allocation * rotorThrusts();
}

Eigen::Vector4d QuadrotorPlant::rotorThrusts() const {
  return impl_->force_model.thrustsAt(impl_->state.getTime());
}

Eigen::Vector4d QuadrotorPlant::commandedThrusts() const { return impl_->force_model.thrust_cmd_n; }

double QuadrotorPlant::time() const { return impl_->state.getTime(); }

bool QuadrotorPlant::inContact() const {
  const Impl& m = *impl_;
  const SimTK::Transform& x = m.body.getBodyTransform(m.state);
  for (const SimTK::Vec3& foot : m.force_model.feet_b)
    if ((x * foot)[2] < 0.0) return true;
  return false;
}

bool QuadrotorPlant::failed() const { return impl_->failed; }
double QuadrotorPlant::internalStep() const { return impl_->h_used_s; }
const Eigen::Matrix4d& QuadrotorPlant::allocation() const { return impl_->force_model.allocation; }
double QuadrotorPlant::mass() const { return impl_->mass_kg; }
const Eigen::Matrix3d& QuadrotorPlant::inertia() const { return impl_->inertia; }

}  // namespace npe

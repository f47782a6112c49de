/// @file scenario.h
/// Scenario files (doc/interfaces.md "Scenario files"): the flight's reference, its length,
/// the start pose, and the simulator options (`sim:` block) with which the plant may
/// differ from the controller's model. ROS-free.
#pragma once

#include "npe_control/core/reference.h"

#include <Eigen/Core>

#include <string>
#include <vector>

namespace npe {

/// Standard deviations of the zero-mean Gaussian noise added to the odometry.
struct OdometryNoise {
  double position_m = 0.0;    ///< [m] world position, per axis, >= 0
  double velocity_mps = 0.0;  ///< [m/s] world velocity, per axis, >= 0
  double attitude_rad = 0.0;  ///< [rad] roll, pitch and yaw, each, >= 0
  double rate_radps = 0.0;    ///< [rad/s] body angular velocity, per axis, >= 0
};

/// Options of the simulated plant (the `sim:` block of a scenario). Defaults give the
/// nominal vehicle with a 20 ms motor lag, no drag, no wind, no external wrench, no noise.
struct SimSettings {
  /// Plant mass = URDF mass * mass_scale (model mismatch). Range [0.001, 10], default 1.
  double mass_scale = 1.0;
  /// Plant inertia = URDF inertia * inertia_scale. Range [0.001, 10], default 1.
  double inertia_scale = 1.0;
  /// [s] first-order lag of each rotor's thrust towards its command; 0 = no lag.
  /// Range [0, 1], default 0.02.
  double motor_time_constant_s = 0.02;
  /// [N per m/s] linear drag per world axis on the air-relative velocity:
  /// F_drag = -drag .* (v - wind). Each >= 0, default 0.
  Eigen::Vector3d drag_nspm = Eigen::Vector3d::Zero();
  /// [m/s] constant wind velocity, world axes (acts only through the drag). Each in
  /// [-30, 30], default 0.
  Eigen::Vector3d wind_mps = Eigen::Vector3d::Zero();
  /// [N] constant external force on the CoM, world axes, from t = 0 (a known disturbance
  /// for the observer; QuadrotorPlant::setExternalWrench() changes it). Each in [-50, 50],
  /// default 0.
  Eigen::Vector3d external_force_n = Eigen::Vector3d::Zero();
  /// [N m] constant external torque, body axes, from t = 0. Each in [-5, 5], default 0.
  Eigen::Vector3d external_torque_nm = Eigen::Vector3d::Zero();
  /// Odometry noise standard deviations (default: none).
  OdometryNoise odometry_noise;
  /// [s] transport delay of the odometry: the controller receives at t the state measured
  /// at t - delay, stamped with its measurement time. Range [0, 0.1], default 0.
  double odometry_delay_s = 0.0;
  /// [m/s^2] gravity, acting along world -z. Range [0, 20], default 9.81 (doc/formulation.md
  /// "Model").
  double gravity_mps2 = 9.81;
  /// [s] upper bound on the internal fixed RK4 step. Near the ground (a foot may touch
  /// within the step) the plant uses a smaller step if the stiff contact needs it for
  /// stability (about 1.25 ms with the defaults). Range [1e-6, 0.02], default 0.005.
  double integrator_step_s = 0.005;
  /// [N/m] total vertical stiffness of the ground contact (shared by four feet). Static
  /// sinking at rest is m g / stiffness (0.33 mm by default). Stiffer ground needs a
  /// smaller internal step near the ground (chosen automatically). Range [1e2, 1e7],
  /// default 2e4.
  double ground_stiffness_npm = 2e4;
  /// Damping ratio of the vertical ground contact. The normal force cannot pull, so even
  /// critical damping (1) lets a hard landing hop a little; 1.5 (default) lands a 1 m drop
  /// without leaving the ground again. Range [0.3, 5].
  double ground_damping_ratio = 1.5;
  /// Coulomb friction coefficient between feet and ground. Range [0, 5], default 0.8.
  double ground_friction = 0.8;

  /// Throws ConfigError "sim.<key>: must be ..." for the first out-of-range field.
  void validate() const;
};

/// One setpoint of a `setpoints` reference.
struct Setpoint {
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();  ///< [m] world
  double yaw_rad = 0.0;                                  ///< [rad]
  double hold_s = 0.0;                                   ///< [s] how long it is held, > 0
};

/// A reference trajectory: a pure function of time, so a controller can sample it at
/// t + k dt for its horizon (sampleHorizon(), core/reference.h). Immutable after
/// construction; safe to share between threads.
///
/// - setpoints: the points in order, each held `hold_s`, the whole list `repeat` times;
///   velocity 0. Before t = 0 the reference is the scenario's start pose; after the last
///   point it stays at the last point.
/// - line_laps: hover at `a` for `lead_in_s` (time to take off), then per speed one lap
///   a -> b -> a flown at that constant speed, with a hover of `pause_s` at b and a hover
///   of `pause_s` back at a after each lap. Velocity is the lap's velocity (it jumps at the
///   ends: a reference, not a flyable trajectory). Before 0 and after the end: hover at a.
/// - lissajous: hover at p(0) for `lead_in_s`, then
///   p(s) = center + amplitude .* sin(2 pi frequency s + phase), s = t - lead_in_s, with
///   the analytic velocity, constant yaw. Before 0 and during the lead-in: hover at p(0).
class Reference final : public ReferenceSource {
 public:
  enum class Type { kSetpoints, kLineLaps, kLissajous };

  /// Default: a setpoint reference holding the origin, yaw 0.
  Reference();

  /// @param points at least one, each hold_s > 0; @param repeat >= 1;
  /// @param start_position_m, start_yaw_rad the pose returned before t = 0.
  static Reference setpoints(const std::vector<Setpoint>& points, int repeat,
                             const Eigen::Vector3d& start_position_m, double start_yaw_rad);
  /// @param a_m, b_m the line's ends [m] (distinct); @param speeds_mps one lap per entry,
  /// each > 0; @param yaw_rad constant yaw; @param pause_s hover at each end [s] >= 0;
  /// @param lead_in_s hover at a before the first lap [s] >= 0.
  static Reference lineLaps(const Eigen::Vector3d& a_m, const Eigen::Vector3d& b_m,
                            const std::vector<double>& speeds_mps, double yaw_rad, double pause_s,
                            double lead_in_s);
  /// @param frequency_hz per axis, >= 0; @param phase_rad per axis; @param lead_in_s >= 0.
  static Reference lissajous(const Eigen::Vector3d& center_m, const Eigen::Vector3d& amplitude_m,
                             const Eigen::Vector3d& frequency_hz, const Eigen::Vector3d& phase_rad,
                             double yaw_rad, double lead_in_s);

  /// The reference at time t [s] (any t, also negative or past the end). No allocation;
  /// never throws.
  ReferencePoint sample(double t_s) const override;

  Type type() const { return type_; }
  /// Name of the type as written in scenario files ("setpoints", "line_laps", "lissajous").
  const char* typeName() const;
  /// [s] time at which the reference's programme ends (setpoints: sum of holds * repeat;
  /// line_laps: lead-in + laps + pauses; lissajous: +infinity, it never ends).
  double naturalDuration() const;

 private:
  Type type_ = Type::kSetpoints;
  // setpoints
  std::vector<Setpoint> points_;
  int repeat_ = 1;
  double cycle_s_ = 0.0;
  Eigen::Vector3d start_position_m_ = Eigen::Vector3d::Zero();
  double start_yaw_rad_ = 0.0;
  // line_laps
  Eigen::Vector3d a_m_ = Eigen::Vector3d::Zero(), b_m_ = Eigen::Vector3d::Zero();
  std::vector<double> speeds_mps_;
  double pause_s_ = 0.0;
  // lissajous
  Eigen::Vector3d center_m_ = Eigen::Vector3d::Zero(), amplitude_m_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d frequency_hz_ = Eigen::Vector3d::Zero(), phase_rad_ = Eigen::Vector3d::Zero();
  // shared
  double yaw_rad_ = 0.0;
  double lead_in_s_ = 0.0;
};

/// A whole scenario file.
struct Scenario {
  std::string name;                                            ///< `name`, non-empty
  double duration_s = 0.0;                                     ///< [s] simulated time, > 0
  Eigen::Vector3d start_position_m = Eigen::Vector3d::Zero();  ///< [m] `start.position`
  double start_yaw_rad = 0.0;                                  ///< [rad] `start.yaw`
  Reference reference;                                         ///< `reference`
  SimSettings sim;                                             ///< `sim` (optional block)
  std::string file;                                            ///< where it was read from
};

/// Reads and validates a scenario file (setup time only). Unknown keys, missing required
/// keys, wrong list lengths and out-of-range values throw npe::ConfigError with one line
/// "<file>: <key path>: <reason>", e.g. "s.yaml: sim.drag: expected 3 numbers, got 2".
///
/// Keys: name, duration (> 0), start {position [3], yaw} (optional, default origin, 0),
/// reference {type, ...}, sim {...} (optional). Reference types:
/// - setpoints: points (list of {position [3], yaw (default 0), hold > 0}), repeat (>= 1,
///   default 1)
/// - line_laps: a [3], b [3], speeds (list, each > 0), yaw (default 0), pause (s, default
///   1.0), lead_in (s, default 3.0)
/// - lissajous: center [3], amplitude [3], frequency [3] (Hz, >= 0), phase [3] (rad,
///   default 0), yaw (default 0), lead_in (s, default 3.0)
/// sim keys: mass_scale, inertia_scale, motor_time_constant, drag [3], wind [3] (m/s, each
/// in [-30, 30]), external_force [3] (N, world, each in [-50, 50]), external_torque [3]
/// (N m, body, each in [-5, 5]), odometry_noise {position, velocity, attitude, rate},
/// gravity, integrator_step, ground_stiffness, ground_damping_ratio, ground_friction (see
/// SimSettings).
/// Every position and amplitude (start, points, a, b, center, amplitude) must lie within
/// +-1e6 m, so that derived lengths and samples stay finite.
Scenario loadScenario(const std::string& file);

}  // namespace npe

#include "npe_control/sim/scenario.h"

#include "npe_control/core/yaml_util.h"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace npe {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kMaxWindMps = 30.0;          // [m/s] per axis (SimSettings::wind_mps)
constexpr double kMaxExternalForceN = 50.0;   // [N] per axis (SimSettings::external_force_n)
constexpr double kMaxExternalTorqueNm = 5.0;  // [N m] per axis (external_torque_nm)

double wrapYaw(double a) {
  if (a > -kPi && a <= kPi) return a;  // keep in-range values bit-exact
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a <= 0.0) a += 2.0 * kPi;
  return a - kPi;
}

ReferencePoint hover(const Eigen::Vector3d& p, double yaw) {
  ReferencePoint r;
  r.position_m = p;
  r.velocity_mps.setZero();
  r.yaw_rad = wrapYaw(yaw);
  return r;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// SimSettings
// ---------------------------------------------------------------------------------------

void SimSettings::validate() const {
  using yaml::checkNonNegative;
  using yaml::checkRange;
  checkRange("sim.mass_scale", mass_scale, 1e-3, 10.0);
  checkRange("sim.inertia_scale", inertia_scale, 1e-3, 10.0);
  checkRange("sim.motor_time_constant", motor_time_constant_s, 0.0, 1.0);
  for (int i = 0; i < 3; ++i) {
    checkNonNegative("sim.drag[" + std::to_string(i) + "]", drag_nspm[i]);
    if (!std::isfinite(drag_nspm[i]))
      throw ConfigError("sim.drag[" + std::to_string(i) + "]: must be finite");
    // Bounded, not only finite: a wind of 1e300 m/s is finite too.
    checkRange("sim.wind[" + std::to_string(i) + "]", wind_mps[i], -kMaxWindMps, kMaxWindMps);
    checkRange("sim.external_force[" + std::to_string(i) + "]", external_force_n[i],
               -kMaxExternalForceN, kMaxExternalForceN);
    checkRange("sim.external_torque[" + std::to_string(i) + "]", external_torque_nm[i],
               -kMaxExternalTorqueNm, kMaxExternalTorqueNm);
  }
  checkRange("sim.odometry_noise.position", odometry_noise.position_m, 0.0, 10.0);
  checkRange("sim.odometry_noise.velocity", odometry_noise.velocity_mps, 0.0, 10.0);
  checkRange("sim.odometry_noise.attitude", odometry_noise.attitude_rad, 0.0, 1.0);
  checkRange("sim.odometry_noise.rate", odometry_noise.rate_radps, 0.0, 10.0);
  checkRange("sim.odometry_delay_s", odometry_delay_s, 0.0, 0.1);
  checkRange("sim.gravity", gravity_mps2, 0.0, 20.0);
  yaml::checkPositive("sim.integrator_step", integrator_step_s);
  checkRange("sim.integrator_step", integrator_step_s, 1e-6, 0.02);
  checkRange("sim.ground_stiffness", ground_stiffness_npm, 1e2, 1e7);
  checkRange("sim.ground_damping_ratio", ground_damping_ratio, 0.3, 5.0);
  checkRange("sim.ground_friction", ground_friction, 0.0, 5.0);
}

// ---------------------------------------------------------------------------------------
// Reference
// ---------------------------------------------------------------------------------------

Reference::Reference() {
  Setpoint origin;
  origin.hold_s = 1.0;
  points_.push_back(origin);
  cycle_s_ = 1.0;
}

Reference Reference::setpoints(const std::vector<Setpoint>& points, int repeat,
                               const Eigen::Vector3d& start_position_m, double start_yaw_rad) {
  if (points.empty()) throw std::invalid_argument("Reference::setpoints: no points");
  if (repeat < 1) throw std::invalid_argument("Reference::setpoints: repeat must be >= 1");
  Reference r;
  r.type_ = Type::kSetpoints;
  r.points_ = points;
  r.repeat_ = repeat;
  r.cycle_s_ = 0.0;
  for (const Setpoint& p : points) {
    if (!(p.hold_s > 0.0)) throw std::invalid_argument("Reference::setpoints: hold must be > 0");
    r.cycle_s_ += p.hold_s;
  }
  r.start_position_m_ = start_position_m;
  r.start_yaw_rad_ = start_yaw_rad;
  return r;
}

Reference Reference::lineLaps(const Eigen::Vector3d& a_m, const Eigen::Vector3d& b_m,
                              const std::vector<double>& speeds_mps, double yaw_rad, double pause_s,
                              double lead_in_s) {
  if ((b_m - a_m).norm() <= 1e-9)
    throw std::invalid_argument("Reference::lineLaps: a and b coincide");
  if (speeds_mps.empty()) throw std::invalid_argument("Reference::lineLaps: no speeds");
  for (double v : speeds_mps)
    if (!(v > 0.0)) throw std::invalid_argument("Reference::lineLaps: speeds must be > 0");
  if (!(pause_s >= 0.0) || !(lead_in_s >= 0.0))
    throw std::invalid_argument("Reference::lineLaps: pause and lead_in must be >= 0");
  Reference r;
  r.type_ = Type::kLineLaps;
  r.points_.clear();
  r.a_m_ = a_m;
  r.b_m_ = b_m;
  r.speeds_mps_ = speeds_mps;
  r.yaw_rad_ = yaw_rad;
  r.pause_s_ = pause_s;
  r.lead_in_s_ = lead_in_s;
  r.start_position_m_ = a_m;
  r.start_yaw_rad_ = yaw_rad;
  return r;
}

Reference Reference::lissajous(const Eigen::Vector3d& center_m, const Eigen::Vector3d& amplitude_m,
                               const Eigen::Vector3d& frequency_hz,
                               const Eigen::Vector3d& phase_rad, double yaw_rad, double lead_in_s) {
  if (!(frequency_hz.minCoeff() >= 0.0))
    throw std::invalid_argument("Reference::lissajous: frequencies must be >= 0");
  if (!(lead_in_s >= 0.0)) throw std::invalid_argument("Reference::lissajous: lead_in < 0");
  Reference r;
  r.type_ = Type::kLissajous;
  r.points_.clear();
  r.center_m_ = center_m;
  r.amplitude_m_ = amplitude_m;
  r.frequency_hz_ = frequency_hz;
  r.phase_rad_ = phase_rad;
  r.yaw_rad_ = yaw_rad;
  r.lead_in_s_ = lead_in_s;
  return r;
}

const char* Reference::typeName() const {
  switch (type_) {
    case Type::kSetpoints:
      return "setpoints";
    case Type::kLineLaps:
      return "line_laps";
    case Type::kLissajous:
      return "lissajous";
  }
  return "unknown";
}

double Reference::naturalDuration() const {
  switch (type_) {
    case Type::kSetpoints:
      return cycle_s_ * repeat_;
    case Type::kLineLaps: {
      const double length = (b_m_ - a_m_).norm();
      double t = lead_in_s_;
      for (double v : speeds_mps_) t += 2.0 * length / v + 2.0 * pause_s_;
      return t;
    }
    case Type::kLissajous:
      return std::numeric_limits<double>::infinity();
  }
  return 0.0;
}

ReferencePoint Reference::sample(double t) const {
  if (!std::isfinite(t)) t = 0.0;
  switch (type_) {
    case Type::kSetpoints: {
      if (t < 0.0) return hover(start_position_m_, start_yaw_rad_);
      const Setpoint& last = points_.back();
      if (t >= cycle_s_ * repeat_) return hover(last.position_m, last.yaw_rad);
      double tc = std::fmod(t, cycle_s_);
      for (const Setpoint& p : points_) {
        if (tc < p.hold_s) return hover(p.position_m, p.yaw_rad);
        tc -= p.hold_s;
      }
      return hover(last.position_m, last.yaw_rad);  // rounding at the cycle's end
    }
    case Type::kLineLaps: {
      if (t < lead_in_s_) return hover(a_m_, yaw_rad_);
      const Eigen::Vector3d d = b_m_ - a_m_;
      const double length = d.norm();
      const Eigen::Vector3d dir = d / length;
      double s = t - lead_in_s_;
      for (double v : speeds_mps_) {
        const double leg = length / v;
        if (s < leg) {
          ReferencePoint r = hover(a_m_ + dir * (v * s), yaw_rad_);
          r.velocity_mps = dir * v;
          return r;
        }
        s -= leg;
        if (s < pause_s_) return hover(b_m_, yaw_rad_);
        s -= pause_s_;
        if (s < leg) {
          ReferencePoint r = hover(b_m_ - dir * (v * s), yaw_rad_);
          r.velocity_mps = -dir * v;
          return r;
        }
        s -= leg;
        if (s < pause_s_) return hover(a_m_, yaw_rad_);
        s -= pause_s_;
      }
      return hover(a_m_, yaw_rad_);
    }
    case Type::kLissajous: {
      const double s = std::max(0.0, t - lead_in_s_);
      ReferencePoint r;
      for (int i = 0; i < 3; ++i) {
        const double w = 2.0 * kPi * frequency_hz_[i];
        r.position_m[i] = center_m_[i] + amplitude_m_[i] * std::sin(w * s + phase_rad_[i]);
        r.velocity_mps[i] =
            t < lead_in_s_ ? 0.0 : amplitude_m_[i] * w * std::cos(w * s + phase_rad_[i]);
      }
      r.yaw_rad = wrapYaw(yaw_rad_);
      return r;
    }
  }
  return hover(start_position_m_, start_yaw_rad_);
}

// ---------------------------------------------------------------------------------------
// Loader
// ---------------------------------------------------------------------------------------

namespace {

// Positions are bounded, not only finite: with a: [-1e308, 0, 1], b: [1e308, 0, 1] the line's
// length would overflow to inf and make every reference sample NaN (likewise center + amplitude
// of a Lissajous figure). 1e6 m is far beyond any flight and keeps every sum finite.
constexpr double kMaxPosition_m = 1e6;

void checkPosition(const std::string& path, const Eigen::Vector3d& v) {
  for (int i = 0; i < 3; ++i)
    yaml::checkRange(path + "[" + std::to_string(i) + "]", v[i], -kMaxPosition_m, kMaxPosition_m);
}

void checkPositiveVectorEntries(const std::string& path, const Eigen::VectorXd& v) {
  for (int i = 0; i < v.size(); ++i)
    yaml::checkPositive(path + "[" + std::to_string(i) + "]", v[i]);
}

Reference parseReference(const YAML::Node& node, const Eigen::Vector3d& start_position,
                         double start_yaw) {
  const std::string path = "reference";
  yaml::requireMap(node, path);
  std::string type;
  yaml::readString(node, path, "type", type, true);
  if (type == "setpoints") {
    yaml::requireKnownKeys(node, path, {"type", "points", "repeat"});
    const YAML::Node points = node["points"];
    if (!points) throw ConfigError("reference.points: missing");
    if (!points.IsSequence() || points.size() == 0)
      throw ConfigError("reference.points: expected a non-empty list of {position, yaw, hold}");
    std::vector<Setpoint> setpoints;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const std::string p = "reference.points[" + std::to_string(i) + "]";
      yaml::requireKnownKeys(points[i], p, {"position", "yaw", "hold"});
      Setpoint sp;
      yaml::readVector3(points[i], p, "position", sp.position_m, true);
      checkPosition(p + ".position", sp.position_m);
      yaml::readDouble(points[i], p, "yaw", sp.yaw_rad);
      yaml::readDouble(points[i], p, "hold", sp.hold_s, true);
      yaml::checkPositive(p + ".hold", sp.hold_s);
      setpoints.push_back(sp);
    }
    int repeat = 1;
    yaml::readInt(node, path, "repeat", repeat);
    yaml::checkRange("reference.repeat", repeat, 1, 1e6);
    return Reference::setpoints(setpoints, repeat, start_position, start_yaw);
  }
  if (type == "line_laps") {
    yaml::requireKnownKeys(node, path, {"type", "a", "b", "speeds", "yaw", "pause", "lead_in"});
    Eigen::Vector3d a, b;
    Eigen::VectorXd speeds;
    double yaw = 0.0, pause = 1.0, lead_in = 3.0;
    yaml::readVector3(node, path, "a", a, true);
    yaml::readVector3(node, path, "b", b, true);
    checkPosition("reference.a", a);
    checkPosition("reference.b", b);
    yaml::readVector(node, path, "speeds", speeds, -1, true);
    checkPositiveVectorEntries("reference.speeds", speeds);
    yaml::readDouble(node, path, "yaw", yaw);
    yaml::readDouble(node, path, "pause", pause);
    yaml::checkNonNegative("reference.pause", pause);
    yaml::readDouble(node, path, "lead_in", lead_in);
    yaml::checkNonNegative("reference.lead_in", lead_in);
    if ((b - a).norm() < 1e-3) throw ConfigError("reference.b: must differ from reference.a");
    return Reference::lineLaps(a, b,
                               std::vector<double>(speeds.data(), speeds.data() + speeds.size()),
                               yaw, pause, lead_in);
  }
  if (type == "lissajous") {
    yaml::requireKnownKeys(node, path,
                           {"type", "center", "amplitude", "frequency", "phase", "yaw", "lead_in"});
    Eigen::Vector3d center, amplitude, frequency, phase = Eigen::Vector3d::Zero();
    double yaw = 0.0, lead_in = 3.0;
    yaml::readVector3(node, path, "center", center, true);
    yaml::readVector3(node, path, "amplitude", amplitude, true);
    checkPosition("reference.center", center);
    checkPosition("reference.amplitude", amplitude);
    yaml::readVector3(node, path, "frequency", frequency, true);
    for (int i = 0; i < 3; ++i)
      yaml::checkRange("reference.frequency[" + std::to_string(i) + "]", frequency[i], 0.0, 100.0);
    yaml::readVector3(node, path, "phase", phase);
    yaml::readDouble(node, path, "yaw", yaw);
    yaml::readDouble(node, path, "lead_in", lead_in);
    yaml::checkNonNegative("reference.lead_in", lead_in);
    return Reference::lissajous(center, amplitude, frequency, phase, yaw, lead_in);
  }
  throw ConfigError("reference.type: unknown type '" + type +
                    "' (allowed: setpoints line_laps lissajous)");
}

SimSettings parseSim(const YAML::Node& node) {
  const std::string path = "sim";
  SimSettings s;
  yaml::requireKnownKeys(
      node, path,
      {"mass_scale", "inertia_scale", "motor_time_constant", "drag", "wind", "external_force",
       "external_torque", "odometry_noise", "odometry_delay_s", "gravity", "integrator_step",
       "ground_stiffness", "ground_damping_ratio", "ground_friction"});
  yaml::readDouble(node, path, "mass_scale", s.mass_scale);
  yaml::readDouble(node, path, "inertia_scale", s.inertia_scale);
  yaml::readDouble(node, path, "motor_time_constant", s.motor_time_constant_s);
  yaml::readVector3(node, path, "drag", s.drag_nspm);
  yaml::readVector3(node, path, "wind", s.wind_mps);
  yaml::readVector3(node, path, "external_force", s.external_force_n);
  yaml::readVector3(node, path, "external_torque", s.external_torque_nm);
  if (const YAML::Node noise = node["odometry_noise"]) {
    const std::string p = "sim.odometry_noise";
    yaml::requireKnownKeys(noise, p, {"position", "velocity", "attitude", "rate"});
    yaml::readDouble(noise, p, "position", s.odometry_noise.position_m);
    yaml::readDouble(noise, p, "velocity", s.odometry_noise.velocity_mps);
    yaml::readDouble(noise, p, "attitude", s.odometry_noise.attitude_rad);
    yaml::readDouble(noise, p, "rate", s.odometry_noise.rate_radps);
  }
  yaml::readDouble(node, path, "odometry_delay_s", s.odometry_delay_s);
  yaml::readDouble(node, path, "gravity", s.gravity_mps2);
  yaml::readDouble(node, path, "integrator_step", s.integrator_step_s);
  yaml::readDouble(node, path, "ground_stiffness", s.ground_stiffness_npm);
  yaml::readDouble(node, path, "ground_damping_ratio", s.ground_damping_ratio);
  yaml::readDouble(node, path, "ground_friction", s.ground_friction);
  s.validate();
  return s;
}

}  // namespace

Scenario loadScenario(const std::string& file) {
  const YAML::Node root = yaml::loadFile(file);  // already "<file>: reason"
  Scenario sc;
  sc.file = file;
  try {
    yaml::requireKnownKeys(root, "", {"name", "duration", "start", "reference", "sim"});
    yaml::readString(root, "", "name", sc.name, true);
    if (sc.name.empty()) throw ConfigError("name: must not be empty");
    yaml::readDouble(root, "", "duration", sc.duration_s, true);
    yaml::checkPositive("duration", sc.duration_s);
    if (const YAML::Node start = root["start"]) {
      yaml::requireKnownKeys(start, "start", {"position", "yaw"});
      yaml::readVector3(start, "start", "position", sc.start_position_m);
      checkPosition("start.position", sc.start_position_m);
      yaml::readDouble(start, "start", "yaw", sc.start_yaw_rad);
    }
    if (sc.start_position_m.z() < 0.0)
      throw ConfigError("start.position: z must be >= 0 (the ground is z = 0)");
    const YAML::Node reference = root["reference"];
    if (!reference) throw ConfigError("reference: missing");
    sc.reference = parseReference(reference, sc.start_position_m, sc.start_yaw_rad);
    const YAML::Node sim = root["sim"];
    if (sim && !sim.IsNull()) sc.sim = parseSim(sim);
  } catch (const ConfigError& e) {
    // A message may quote a raw newline from the file; oneLine() keeps it one line.
    throw ConfigError(yaml::oneLine(file + ": " + e.what()));
  } catch (const YAML::Exception& e) {
    throw ConfigError(yaml::oneLine(file + ": " + e.what()));
  }
  return sc;
}

}  // namespace npe

#include "npe_control/core/settings.h"

#include "npe_control/core/file_util.h"

#include <cmath>

namespace npe {
namespace {

using yaml::checkNonNegative;
using yaml::checkPositive;
using yaml::checkRange;

template <int Size>
void readFixed(const YAML::Node& node, const std::string& path, const char* key,
               Eigen::Matrix<double, Size, 1>& value) {
  Eigen::VectorXd v = value;
  yaml::readVector(node, path, key, v, Size);
  value = v;
}

std::string dirName(const std::string& file) {
  const auto slash = file.find_last_of('/');
  return slash == std::string::npos ? std::string(".") : file.substr(0, slash);
}

std::string resolve(const std::string& base_dir, const std::string& path) {
  if (path.empty() || path[0] == '/') return path;
  return base_dir + "/" + path;
}

}  // namespace

void NpeSettings::validate() const {
  checkPositive("model.gravity_mps2", model.gravity_mps2);
  checkRange("model.horizon", model.horizon, 1, 50);
  checkRange("model.dt_s", model.dt_s, 1e-4, 0.2);
  checkRange("model.rk4_substeps", model.rk4_substeps, 1, 20);
  for (int i = 0; i < 3; ++i)
    checkRange("model.drag_nspm[" + std::to_string(i) + "]", model.drag_nspm[i], 0.0, 10.0);
  // Bounded so that the terminal cost's Riccati iteration converges (a weight of 1e308
  // overflowed it; fuzz_scenario).
  for (int i = 0; i < 12; ++i)
    checkRange("weights.q[" + std::to_string(i) + "]", weights.q[i], 0.0, 1e6);
  for (int i = 0; i < 4; ++i)
    checkRange("weights.r[" + std::to_string(i) + "]", weights.r[i], 1e-6, 1e6);
  for (int i = 0; i < 2; ++i)
    checkPositive("weights.feedforward_accel_max_mps2[" + std::to_string(i) + "]",
                  weights.feedforward_accel_max_mps2[i]);
  for (int i = 0; i < 3; ++i) {
    checkPositive("bounds.velocity_max_mps[" + std::to_string(i) + "]", bounds.velocity_max_mps[i]);
    checkPositive("bounds.torque_max_nm[" + std::to_string(i) + "]", bounds.torque_max_nm[i]);
  }
  checkRange("bounds.roll_max_rad", bounds.roll_max_rad, 1e-3, 1.5);
  checkRange("bounds.pitch_max_rad", bounds.pitch_max_rad, 1e-3, 1.5);
  checkNonNegative("bounds.thrust_min_weight", bounds.thrust_min_weight);
  if (!(bounds.thrust_max_weight > bounds.thrust_min_weight))
    throw ConfigError("bounds.thrust_max_weight: must be > bounds.thrust_min_weight");
  if (!(bounds.thrust_max_weight > 1.0))
    throw ConfigError("bounds.thrust_max_weight: must be > 1 (the vehicle must be able to hover)");
  if (!(bounds.thrust_min_weight < 1.0))
    throw ConfigError("bounds.thrust_min_weight: must be < 1 (the vehicle must be able to hover)");
  checkPositive("nlp.ftol_rel", nlp.ftol_rel);
  checkPositive("nlp.xtol_rel", nlp.xtol_rel);
  checkPositive("nlp.constraint_tol", nlp.constraint_tol);
  checkRange("nlp.max_evaluations", nlp.max_evaluations, 1, 1e6);
  checkPositive("nlp.time_limit_s", nlp.time_limit_s);
  checkNonNegative("nlp.accept_max_violation", nlp.accept_max_violation);
  checkPositive("nlp.accept_max_ubar", nlp.accept_max_ubar);
  checkRange("nlp.sqp_max_iterations", nlp.sqp_max_iterations, 0, 100);
  checkPositive("nlp.sqp_step_ratio", nlp.sqp_step_ratio);
  checkRange("nlp.sqp_step_ratio", nlp.sqp_step_ratio, 0.0, 1.0);
  checkPositive("nlp.elastic_linear", nlp.elastic_linear);
  checkPositive("nlp.elastic_quadratic", nlp.elastic_quadratic);
  checkRange("qp.tolerance", qp.tolerance, 1e-15, 1e-3);
  checkRange("qp.max_iterations", qp.max_iterations, 1, 1e6);
  checkNonNegative("validity.tol_dual", validity.tol_dual);
  checkNonNegative("validity.tol_primal", validity.tol_primal);
  checkPositive("validity.eps", validity.eps);
  checkPositive("validity.delta", validity.delta);
  checkNonNegative("validity.tol_g", validity.tol_g);
  checkRange("validity.refine_eps", validity.refine_eps, 0.0, validity.eps);
  checkPositive("validity.refine_max_speed_mps", validity.refine_max_speed_mps);
  checkPositive("validity.refine_max_rate_radps", validity.refine_max_rate_radps);
  checkRange("validity.near_eps", validity.near_eps, 0.0, 1.0);
  checkRange("table.max_size", table.max_size, 1, 10000);
  checkRange("table.successor_links", table.successor_links, 0, 4);
  checkRange("intermediate.horizon", intermediate.horizon, 1, model.horizon);
  checkPositive("intermediate.slack_quadratic", intermediate.slack_quadratic);
  checkNonNegative("intermediate.slack_linear", intermediate.slack_linear);
  for (int i = 0; i < 3; ++i) {
    const std::string idx = "[" + std::to_string(i) + "]";
    checkPositive("pd.kp_position" + idx, pd.kp_position[i]);
    checkNonNegative("pd.kd_position" + idx, pd.kd_position[i]);
    checkPositive("pd.kp_attitude" + idx, pd.kp_attitude[i]);
    checkNonNegative("pd.kd_attitude" + idx, pd.kd_attitude[i]);
  }
  checkRange("pd.max_tilt_rad", pd.max_tilt_rad, 1e-3, 1.5);
  checkPositive("observer.force_bandwidth_radps", observer.force_bandwidth_radps);
  checkRange("observer.force_bandwidth_radps", observer.force_bandwidth_radps, 0.0, 50.0);
  checkPositive("observer.torque_bandwidth_radps", observer.torque_bandwidth_radps);
  checkRange("observer.torque_bandwidth_radps", observer.torque_bandwidth_radps, 0.0, 50.0);
  for (int i = 0; i < 3; ++i) {
    const std::string idx = "[" + std::to_string(i) + "]";
    checkPositive("observer.force_max_n" + idx, observer.force_max_n[i]);
    checkPositive("observer.torque_max_nm" + idx, observer.torque_max_nm[i]);
  }
  checkPositive("observer.max_gap_s", observer.max_gap_s);
  checkRange("observer.max_gap_s", observer.max_gap_s, 0.0, 1.0);
  checkRange("observer.thrust_effectiveness_bandwidth_radps",
             observer.thrust_effectiveness_bandwidth_radps, 0.0, 5.0);
  checkPositive("observer.thrust_effectiveness_range[0]", observer.thrust_effectiveness_range[0]);
  checkRange("observer.thrust_effectiveness_range[0]", observer.thrust_effectiveness_range[0], 0.0,
             1.0);
  checkRange("observer.thrust_effectiveness_range[1]", observer.thrust_effectiveness_range[1], 1.0,
             2.0);
  if (!(vehicle.mass_kg > 0.0)) throw ConfigError("model.urdf: vehicle not loaded");
  if (bounds.thrust_max_weight * vehicle.mass_kg * model.gravity_mps2 >
      4.0 * vehicle.rotor_max_thrust_n + 1e-9)
    throw ConfigError("bounds.thrust_max_weight: exceeds what the four rotors can give (" +
                      std::to_string(4.0 * vehicle.rotor_max_thrust_n) + " N)");
}

NpeSettings parseSettings(const std::string& yaml_text, const std::string& base_dir,
                          const std::string& origin) {
  NpeSettings s;
  s.source_file = origin;
  try {
    YAML::Node root;
    try {
      root = YAML::Load(yaml_text);
    } catch (const YAML::Exception& e) {
      throw ConfigError(std::string("YAML syntax: ") + e.what());
    }
    yaml::requireKnownKeys(root, "",
                           {"model", "weights", "bounds", "nlp", "qp", "validity", "table",
                            "intermediate", "pd", "observer"});
    if (const YAML::Node n = root["model"]) {
      yaml::requireKnownKeys(
          n, "model", {"urdf", "gravity_mps2", "horizon", "dt_s", "rk4_substeps", "drag_nspm"});
      yaml::readString(n, "model", "urdf", s.model.urdf);
      yaml::readDouble(n, "model", "gravity_mps2", s.model.gravity_mps2);
      yaml::readInt(n, "model", "horizon", s.model.horizon);
      yaml::readDouble(n, "model", "dt_s", s.model.dt_s);
      yaml::readInt(n, "model", "rk4_substeps", s.model.rk4_substeps);
      yaml::readVector3(n, "model", "drag_nspm", s.model.drag_nspm);
    }
    if (const YAML::Node n = root["weights"]) {
      yaml::requireKnownKeys(
          n, "weights",
          {"q", "r", "terminal_cost", "reference_feedforward", "feedforward_accel_max_mps2"});
      readFixed<12>(n, "weights", "q", s.weights.q);
      readFixed<4>(n, "weights", "r", s.weights.r);
      yaml::readBool(n, "weights", "terminal_cost", s.weights.terminal_cost);
      yaml::readBool(n, "weights", "reference_feedforward", s.weights.reference_feedforward);
      readFixed<2>(n, "weights", "feedforward_accel_max_mps2",
                   s.weights.feedforward_accel_max_mps2);
    }
    if (const YAML::Node n = root["bounds"]) {
      yaml::requireKnownKeys(n, "bounds",
                             {"velocity_max_mps", "roll_max_rad", "pitch_max_rad",
                              "thrust_min_weight", "thrust_max_weight", "torque_max_nm"});
      yaml::readVector3(n, "bounds", "velocity_max_mps", s.bounds.velocity_max_mps);
      yaml::readDouble(n, "bounds", "roll_max_rad", s.bounds.roll_max_rad);
      yaml::readDouble(n, "bounds", "pitch_max_rad", s.bounds.pitch_max_rad);
      yaml::readDouble(n, "bounds", "thrust_min_weight", s.bounds.thrust_min_weight);
      yaml::readDouble(n, "bounds", "thrust_max_weight", s.bounds.thrust_max_weight);
      yaml::readVector3(n, "bounds", "torque_max_nm", s.bounds.torque_max_nm);
    }
    if (const YAML::Node n = root["nlp"]) {
      yaml::requireKnownKeys(
          n, "nlp",
          {"ftol_rel", "xtol_rel", "constraint_tol", "max_evaluations", "time_limit_s",
           "accept_max_violation", "accept_max_ubar", "sqp_max_iterations", "sqp_step_ratio",
           "slsqp_on_infeasible_start", "elastic", "elastic_linear", "elastic_quadratic"});
      yaml::readDouble(n, "nlp", "ftol_rel", s.nlp.ftol_rel);
      yaml::readDouble(n, "nlp", "xtol_rel", s.nlp.xtol_rel);
      yaml::readDouble(n, "nlp", "constraint_tol", s.nlp.constraint_tol);
      yaml::readInt(n, "nlp", "max_evaluations", s.nlp.max_evaluations);
      yaml::readDouble(n, "nlp", "time_limit_s", s.nlp.time_limit_s);
      yaml::readDouble(n, "nlp", "accept_max_violation", s.nlp.accept_max_violation);
      yaml::readDouble(n, "nlp", "accept_max_ubar", s.nlp.accept_max_ubar);
      yaml::readInt(n, "nlp", "sqp_max_iterations", s.nlp.sqp_max_iterations);
      yaml::readDouble(n, "nlp", "sqp_step_ratio", s.nlp.sqp_step_ratio);
      yaml::readBool(n, "nlp", "slsqp_on_infeasible_start", s.nlp.slsqp_on_infeasible_start);
      yaml::readBool(n, "nlp", "elastic", s.nlp.elastic);
      yaml::readDouble(n, "nlp", "elastic_linear", s.nlp.elastic_linear);
      yaml::readDouble(n, "nlp", "elastic_quadratic", s.nlp.elastic_quadratic);
    }
    if (const YAML::Node n = root["qp"]) {
      yaml::requireKnownKeys(n, "qp", {"tolerance", "max_iterations"});
      yaml::readDouble(n, "qp", "tolerance", s.qp.tolerance);
      yaml::readInt(n, "qp", "max_iterations", s.qp.max_iterations);
    }
    if (const YAML::Node n = root["validity"]) {
      yaml::requireKnownKeys(
          n, "validity",
          {"tol_dual", "tol_primal", "eps", "delta", "tol_g", "refine_eps", "refine_max_speed_mps",
           "refine_max_rate_radps", "near_eps", "newton_step"});
      yaml::readDouble(n, "validity", "tol_dual", s.validity.tol_dual);
      yaml::readDouble(n, "validity", "tol_primal", s.validity.tol_primal);
      yaml::readDouble(n, "validity", "eps", s.validity.eps);
      yaml::readDouble(n, "validity", "delta", s.validity.delta);
      yaml::readDouble(n, "validity", "tol_g", s.validity.tol_g);
      yaml::readDouble(n, "validity", "refine_eps", s.validity.refine_eps);
      yaml::readDouble(n, "validity", "refine_max_speed_mps", s.validity.refine_max_speed_mps);
      yaml::readDouble(n, "validity", "refine_max_rate_radps", s.validity.refine_max_rate_radps);
      yaml::readDouble(n, "validity", "near_eps", s.validity.near_eps);
      yaml::readBool(n, "validity", "newton_step", s.validity.newton_step);
    }
    if (const YAML::Node n = root["table"]) {
      yaml::requireKnownKeys(
          n, "table",
          {"max_size", "backfill_misses", "solve_ahead", "neighbour_regions", "successor_links"});
      yaml::readInt(n, "table", "max_size", s.table.max_size);
      yaml::readBool(n, "table", "backfill_misses", s.table.backfill_misses);
      yaml::readBool(n, "table", "solve_ahead", s.table.solve_ahead);
      yaml::readBool(n, "table", "neighbour_regions", s.table.neighbour_regions);
      yaml::readInt(n, "table", "successor_links", s.table.successor_links);
    }
    if (const YAML::Node n = root["intermediate"]) {
      yaml::requireKnownKeys(
          n, "intermediate",
          {"horizon", "slack_quadratic", "slack_linear", "thrust_tilt_compensation", "local_qp"});
      yaml::readInt(n, "intermediate", "horizon", s.intermediate.horizon);
      yaml::readDouble(n, "intermediate", "slack_quadratic", s.intermediate.slack_quadratic);
      yaml::readDouble(n, "intermediate", "slack_linear", s.intermediate.slack_linear);
      yaml::readBool(n, "intermediate", "thrust_tilt_compensation",
                     s.intermediate.thrust_tilt_compensation);
      yaml::readBool(n, "intermediate", "local_qp", s.intermediate.local_qp);
    }
    if (const YAML::Node n = root["pd"]) {
      yaml::requireKnownKeys(
          n, "pd", {"kp_position", "kd_position", "kp_attitude", "kd_attitude", "max_tilt_rad"});
      yaml::readVector3(n, "pd", "kp_position", s.pd.kp_position);
      yaml::readVector3(n, "pd", "kd_position", s.pd.kd_position);
      yaml::readVector3(n, "pd", "kp_attitude", s.pd.kp_attitude);
      yaml::readVector3(n, "pd", "kd_attitude", s.pd.kd_attitude);
      yaml::readDouble(n, "pd", "max_tilt_rad", s.pd.max_tilt_rad);
    }
    if (const YAML::Node n = root["observer"]) {
      yaml::requireKnownKeys(
          n, "observer",
          {"enabled", "force_bandwidth_radps", "torque_bandwidth_radps", "force_max_n",
           "torque_max_nm", "max_gap_s", "thrust_effectiveness_bandwidth_radps",
           "thrust_effectiveness_range"});
      yaml::readBool(n, "observer", "enabled", s.observer.enabled);
      yaml::readDouble(n, "observer", "force_bandwidth_radps", s.observer.force_bandwidth_radps);
      yaml::readDouble(n, "observer", "torque_bandwidth_radps", s.observer.torque_bandwidth_radps);
      yaml::readVector3(n, "observer", "force_max_n", s.observer.force_max_n);
      yaml::readVector3(n, "observer", "torque_max_nm", s.observer.torque_max_nm);
      yaml::readDouble(n, "observer", "max_gap_s", s.observer.max_gap_s);
      yaml::readDouble(n, "observer", "thrust_effectiveness_bandwidth_radps",
                       s.observer.thrust_effectiveness_bandwidth_radps);
      readFixed<2>(n, "observer", "thrust_effectiveness_range",
                   s.observer.thrust_effectiveness_range);
    }
    try {
      s.vehicle = loadVehicleFromUrdf(resolve(base_dir, s.model.urdf));
    } catch (const std::runtime_error& e) {
      throw ConfigError(std::string("model.urdf: ") + e.what());
    }
    s.validate();
  } catch (const ConfigError& e) {
    throw ConfigError(yaml::oneLine(origin + ": " + e.what()));
  } catch (const YAML::Exception& e) {
    // yaml-cpp also throws outside YAML::Load (a conversion or subscript on an odd node);
    // callers expect a ConfigError.
    throw ConfigError(yaml::oneLine(origin + ": " + e.what()));
  }
  return s;
}

NpeSettings loadSettings(const std::string& yaml_file) {
  // readRegularFile(): a device, FIFO, directory or huge file is refused with a reason
  // instead of hanging or filling memory (see file_util.h).
  std::string text, why;
  if (!readRegularFile(yaml_file, kMaxTextFileBytes, &text, &why))
    throw ConfigError(yaml::oneLine(yaml_file + ": " + why));
  return parseSettings(text, dirName(yaml_file), yaml_file);
}

std::string defaultConfigPath() { return std::string(NPE_DEFAULT_CONFIG_DIR) + "/npe.yaml"; }

}  // namespace npe

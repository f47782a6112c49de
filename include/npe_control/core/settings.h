/// @file settings.h
/// Every controller setting (config/npe.yaml), as plain structs with unit-tagged defaults,
/// and the one loader that validates them. The nodes and tools all use loadSettings().
#pragma once

#include "npe_control/core/qp_solver.h"
#include "npe_control/core/vehicle.h"
#include "npe_control/core/yaml_util.h"

#include <Eigen/Core>

#include <string>

namespace npe {

/// Prediction model and horizon (paper eq. 1, 14).
struct ModelSettings {
  std::string urdf = "quadrotor.urdf";  ///< vehicle URDF, relative to the YAML file's folder
  double gravity_mps2 = 9.81;           ///< g [m/s^2], > 0
  int horizon = 10;                     ///< N, prediction steps, [1, 50]
  double dt_s = 0.02;                   ///< prediction step [s], (0, 0.2]
  int rk4_substeps = 1;                 ///< RK4 stages per prediction step, [1, 20]
  /// Linear air drag of the vehicle per world axis [N s/m], each >= 0: the model's v' gains
  /// -drag v / m. A vehicle property like the mass; what it gets wrong, the observer takes.
  Eigen::Vector3d drag_nspm = Eigen::Vector3d::Constant(0.1);
};

/// Cost weights (paper J, with the terminal cost of doc/formulation.md "NLP").
struct WeightSettings {
  /// State weights diag(Q) on [p v xi w], each in [0, 1e6] (12 entries).
  Eigen::Matrix<double, 12, 1> q =
      (Eigen::Matrix<double, 12, 1>() << 10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1).finished();
  /// Input weights diag(R) on [F tau_x tau_y tau_z] about hover, each in [1e-6, 1e6].
  Eigen::Vector4d r = (Eigen::Vector4d() << 0.1, 10, 10, 10).finished();
  bool terminal_cost = true;  ///< add Pf = DARE(A_h, B_h, Q, R) on the last state
  /// Take the cost's tilt and thrust targets from the reference's acceleration too, not only
  /// from the disturbance (MpcProblem::stepTarget; doc/formulation.md "Cost targets").
  bool reference_feedforward = true;
  /// Clamp of that acceleration [m/s^2]: |a_xy| <= [0], |a_z| <= [1], each > 0. A reference
  /// whose velocity jumps asks for no more than this.
  Eigen::Vector2d feedforward_accel_max_mps2{6.0, 3.0};
};

/// Box constraints g(x, u) <= 0 (paper Sect. III).
struct BoundSettings {
  Eigen::Vector3d velocity_max_mps{3.5, 3.5, 1.0};  ///< |v_i| <= this [m/s], > 0 (world axes)
  double roll_max_rad = 0.6;                        ///< |roll| <= this [rad], (0, 1.5)
  double pitch_max_rad = 0.6;                       ///< |pitch| <= this [rad], (0, 1.5)
  double thrust_min_weight = 0.3;                   ///< F >= this * m g, [0, thrust_max_weight)
  double thrust_max_weight = 2.0;                   ///< F <= this * m g, > thrust_min_weight
  Eigen::Vector3d torque_max_nm{0.5, 0.5, 0.1};     ///< |tau_i| <= this [N m], > 0
};

/// The NLP solver (Gauss-Newton SQP, NLopt LD_SLSQP as its fallback) and the acceptance test
/// of doc/formulation.md "NLP".
struct NlpSettings {
  double ftol_rel = 1e-12;             ///< relative cost tolerance, > 0
  double xtol_rel = 1e-8;              ///< relative input tolerance, > 0
  double constraint_tol = 1e-8;        ///< NLopt's tolerance on each state-bound row, > 0
  int max_evaluations = 500;           ///< cost evaluations per solve, >= 1
  double time_limit_s = 0.5;           ///< wall-time limit of one solve [s], > 0
  double accept_max_violation = 1e-6;  ///< accept only if max g <= this (rollout), >= 0
  double accept_max_ubar = 1e-3;       ///< accept only if |Ubar(0)|_inf of the local QP <= this
  /// Gauss-Newton SQP iterations before SLSQP (NlpSolver::sqp): each solves the local QP at
  /// the iterate with our QP solver; converged and feasible, SLSQP is skipped, else SLSQP
  /// solves from the initial inputs as without it. [0, 100]; 0: SLSQP only.
  int sqp_max_iterations = 30;
  /// The SQP has converged when its QP step's |.|_inf is <= this times accept_max_ubar; the
  /// step is not taken, so the acceptance test (that same QP) passes. (0, 1].
  double sqp_step_ratio = 0.1;
  /// Whether SLSQP still runs when the SQP's first subproblem has no solution (the state
  /// bounds linearised at the initial inputs cannot hold: the plant is past a bound). false:
  /// the solve reports kInfeasible at once.
  bool slsqp_on_infeasible_start = false;
  /// Where the SQP's first subproblem has no solution, solve the elastic NLP instead: the
  /// state rows may be violated at the cost elastic_linear c + elastic_quadratic c^2 / 2 per
  /// row and unit of violation c (an exact penalty: where the bounds can hold and the rows'
  /// multipliers stay below elastic_linear, its solution is the NLP's). Its solutions
  /// (NlpStatus::kElastic) make elements too, whose violated rows are penalties in their law
  /// (doc/formulation.md "Elastic rows"). false: such starts are kInfeasible.
  bool elastic = true;
  double elastic_linear = 1000.0;    ///< rho [cost per state unit], > 0
  double elastic_quadratic = 1.0e4;  ///< [cost per state unit^2], > 0
};

/// Validity of a table element (doc/formulation.md "Validity").
struct ValiditySettings {
  double tol_dual = 1e-6;    ///< lam_a(theta) >= -tol_dual, >= 0
  double tol_primal = 1e-6;  ///< inactive slack >= -tol_primal, >= 0
  double eps = 0.1;          ///< scaled Lagrangian gradient bound (paper eq. 11), > 0
  double delta = 1e-2;       ///< |lam_j g_j| <= delta [cost units], > 0
  double tol_g = 1e-3;       ///< nonlinear rollout feasibility max g <= tol_g, >= 0
  /// While the reference holds still, a serving element whose scaled stationarity residual
  /// (the eps test's ratio) exceeds this sends the idle worker to solve the NLP at the
  /// current point, so a hold is flown by an exact law, not one used at the edge of its
  /// region (which leaves a steady offset). [0, eps]; 0 disables.
  double refine_eps = 0.01;
  /// ... and only while the vehicle has settled: |v| <= refine_max_speed_mps [m/s] and
  /// |omega| <= refine_max_rate_radps [rad/s] (2-norms), both > 0. A steady offset exists only
  /// at rest; while the vehicle still moves the point changes every tick, and an element
  /// solved there would serve a few ticks of one approach.
  double refine_max_speed_mps = 0.2;
  double refine_max_rate_radps = 0.4;
  /// When no element is valid, one that fails the nonlinear test only on stationarity, with
  /// a ratio <= near_eps (its rollout feasible, complementarity within delta), flies the tick
  /// instead of the intermediate controller (the NLP is still solved there). [0, 1]; <= eps:
  /// off (a failing ratio exceeds eps).
  double near_eps = 0.2;
  /// The command of a valid element is the law's input less one Newton step on the NLP's
  /// Lagrangian gradient (ValidityChecker::control); false: the law's input (paper eq. 10).
  bool newton_step = true;
};

/// The learned table (Alg. 1, 2).
struct TableSettings {
  int max_size = 2000;  ///< elements kept (LRU eviction), [1, 10000]
  /// A tick the table missed while the worker was busy is remembered (the latest one); if
  /// the element that arrives next does not cover it either, the worker solves it when next
  /// idle, so that the table also covers the states a flight passed while it was learning.
  /// Off by default: on the shipped scenarios it added 1-8 NLPs per flight and changed
  /// neither the second flights' NLPs nor their intermediate ticks (doc/measurements.md).
  bool backfill_misses = false;
  /// A job started on a miss solves the NLP at the state predicted for when its element
  /// arrives (the model, the tick's command held over the worker's recent delivery time,
  /// the references moved on as far), not at the state it was posted at, which the vehicle
  /// has left by then.
  bool solve_ahead = false;
  /// A job started on a miss first tries the law of a neighbouring critical region of the
  /// newest element's local QP (the region that holds the missed theta: its active set there,
  /// doc/formulation.md "Neighbouring regions"); it becomes an element without an NLP if it
  /// passes both validity tests at the missed tick, else the NLP is solved as before. Not
  /// for jobs solved ahead (solve_ahead), refinements or backfills: those solve the NLP.
  bool neighbour_regions = true;
  /// Successor links per element, [0, 4]; 0: off. When the element that served the last
  /// tick fails, the elements that took over from it the last times it failed are tested
  /// first, before the rest of the LRU order: a lap flown again hands over from element to
  /// element as the last lap did, without testing every element used since (each one that
  /// passes the linear test and fails the nonlinear costs ~2.4 us). Only the order changes:
  /// the element that serves passes both validity tests as before.
  int successor_links = 2;
};

/// Intermediate controller (paper eqs. 12-13) and the linear MPC baseline.
struct IntermediateSettings {
  int horizon = 10;              ///< Nt, [1, model.horizon]
  double slack_quadratic = 1e4;  ///< P of 1/2 c'Pc, > 0
  double slack_linear = 100.0;   ///< rho of rho 1'c (exact penalty), >= 0
  /// The model about hover has no tilt in its thrust: command F / (cos roll cos pitch) of
  /// the measured attitude, so that the QP's thrust is the vertical force it predicts.
  bool thrust_tilt_compensation = true;
  /// NPE's misses are flown by the newest learnt element's local QP, solved at the tick's
  /// theta with soft state rows (LocalIntermediate), and by this linear MPC about hover only
  /// before the first element is learnt, where that QP fails, or where this MPC's plan is the
  /// better one by the elastic NLP's objective (judged at the start of each run of misses,
  /// and at a new element's first miss while the linear MPC flies). false: the linear MPC
  /// always.
  bool local_qp = true;
};

/// Cascaded PD baseline: position PD -> desired acceleration -> thrust and attitude,
/// attitude PD -> moments (scaled by the inertia). Gains are per axis.
struct PdSettings {
  Eigen::Vector3d kp_position{4.0, 4.0, 6.0};       ///< [1/s^2] > 0, acceleration per m of error
  Eigen::Vector3d kd_position{3.0, 3.0, 4.0};       ///< [1/s] >= 0, acceleration per m/s of error
  Eigen::Vector3d kp_attitude{150.0, 150.0, 40.0};  ///< [1/s^2] > 0 (roll, pitch, yaw)
  Eigen::Vector3d kd_attitude{25.0, 25.0, 12.0};    ///< [1/s] >= 0 (body rates)
  double max_tilt_rad = 0.6;  ///< limit on the commanded roll/pitch [rad], (0, 1.5]
};

/// Disturbance observer (DisturbanceObserver): a steady-state observer of the external
/// force (world frame) and torque (body frame) from the measured velocity and body rates.
/// Not part of the table signature: the gains do not change the learned laws.
struct ObserverSettings {
  bool enabled = true;  ///< false: the estimate stays zero (the controllers see no disturbance)
  /// [rad/s] bandwidth of the force channel, (0, 50]; critically damped, so the estimate
  /// of a step settles to 2 % in about 5.8 / bandwidth.
  double force_bandwidth_radps = 2.5;
  double torque_bandwidth_radps = 5.0;            ///< [rad/s] of the torque channel, (0, 50]
  Eigen::Vector3d force_max_n{3.0, 3.0, 5.0};     ///< |f_i| <= this [N] (world axes), > 0
  Eigen::Vector3d torque_max_nm{0.1, 0.1, 0.05};  ///< |tau_i| <= this [N m] (body axes), > 0
  double max_gap_s = 0.05;  ///< [s] (0, 1]: a longer gap between updates re-initialises
  /// [rad/s] [0, 5]: how fast the thrust-direction part of the force estimate is moved into
  /// the thrust effectiveness (achieved / commanded thrust); 0 keeps the effectiveness at 1.
  double thrust_effectiveness_bandwidth_radps = 0.5;
  /// [min, max] of the thrust effectiveness, 0 < min <= 1 <= max <= 2.
  Eigen::Vector2d thrust_effectiveness_range{0.5, 1.5};
};

/// All controller settings, as in config/npe.yaml.
struct NpeSettings {
  ModelSettings model;
  WeightSettings weights;
  BoundSettings bounds;
  NlpSettings nlp;
  /// Our active-set QP solver (QpSettings, qp_solver.h): tolerance in [1e-15, 1e-3],
  /// max_iterations in [1, 1e6].
  QpSettings qp = {500, 1e-9};
  ValiditySettings validity;
  TableSettings table;
  IntermediateSettings intermediate;
  PdSettings pd;
  ObserverSettings observer;
  VehicleParams vehicle;    ///< loaded from model.urdf
  std::string source_file;  ///< the YAML file these came from ("" for defaults)

  /// Throws ConfigError naming the first bad value.
  void validate() const;
};

/// Reads and validates a YAML file, refusing unknown keys; loads the URDF it names.
/// Throws ConfigError with a one-line "file: key: reason" message. Setup time only.
NpeSettings loadSettings(const std::string& yaml_file);

/// Same as loadSettings() from YAML text; `base_dir` resolves the relative URDF path.
NpeSettings parseSettings(const std::string& yaml_text, const std::string& base_dir,
                          const std::string& origin_name);

/// Path of the shipped config/npe.yaml (from the source tree, for tools and tests).
std::string defaultConfigPath();

}  // namespace npe

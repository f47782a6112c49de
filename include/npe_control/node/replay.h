/// @file replay.h
/// npe_replay's engine (doc/interfaces.md "npe_replay"): a bag of an npe_controller flight
/// fed through the node's own path, the InputGate's message checks and one
/// Supervisor::tick() per recorded tick, at the recorded times, with the controller the
/// factory makes (core/controller.h); the commands it would have sent set beside the
/// recorded ones. No ROS master: the bag is read with rosbag's storage API.
///
/// The ticks are the recorded ones: npe/status's stamps (one per tick of the node's query
/// thread), else command/wrench's, else 200 Hz over the odometry. Each tick sees the
/// odometry and references the bag received up to the tick's start (the stamp less the
/// tick's own time so far); the Supervisor runs on the node's clock (its deadlines and how
/// late each tick woke, from the status). With npe/status in the bag the messages are those the
/// recorded tick flew on, which the recorder may have received a little before or after the node
/// (or, while a connection was being set up, not at all): the odometry and the reference of
/// the status's odometry_stamp and reference_stamp, else the odometry whose state is the
/// status's (position, velocity, attitude) and the reference that makes the tick's first
/// sample r1 closest to the recorded one; a flying tick whose stamped odometry the bag
/// lacks gets one made of the status's state; a tick that had no valid odometry yet none,
/// and the odometry's age is taken such that the Supervisor finds the recorded mode (the
/// node's receipt times are not in the bag). NPE's
/// worker runs deterministically: a job's element is delivered a fixed number of ticks
/// after the job was posted: by default the latency of the flight's own job posted at the
/// same tick (npe/status: from job_posted to element_added, or to the tick in which
/// nlp_running fell), else their median; or a fixed number of ticks.
#pragma once

#include "npe_control/core/controller.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/conversions.h"

#include <geometry_msgs/PoseStamped.h>
#include <nav_msgs/Odometry.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>

#include <Eigen/Core>

#include <string>
#include <vector>

namespace npe {

/// The topics npe_replay reads (those of launch/sim_common.launch's recorder).
struct ReplayTopics {
  std::string odometry = "/odometry";
  std::string reference = "/reference";
  std::string setpoint = "/setpoint";
  std::string command = "/command/wrench";
  std::string status = "/npe/status";
};

/// One recorded tick: its time and what the node did in it.
struct RecordedTick {
  double stamp_s = 0.0;      ///< [s] ROS time of the tick's messages (after its controller)
  double elapsed_ms = 0.0;   ///< [ms] from the tick's start to the stamp (status: control_step_ms)
  double late_ms = 0.0;      ///< status: wakeup_late_ms, how late after its deadline it woke
  bool has_status = false;   ///< the fields below the command come from npe/status
  bool has_command = false;  ///< u is known (status command, or command/wrench)
  Vector4 u = Vector4::Zero();  ///< the command sent
  int id = kBaselineId;         ///< status: active_id
  int mode = 0;                 ///< status: mode (ControlMode's values)
  Eigen::Vector3d position = Eigen::Vector3d::Zero(), velocity = Eigen::Vector3d::Zero(),
                  attitude = Eigen::Vector3d::Zero();  ///< status: the state flown on
  bool job_posted = false, nlp_running = false, element_added = false;  ///< status
  Vector6 d = Vector6::Zero();  ///< status: the disturbance estimate given to the controller
  Eigen::Vector3d reference = Eigen::Vector3d::Zero();  ///< status: r1's position [m]
  double reference_yaw = 0.0;                           ///< status: r1's yaw [rad]
  /// status: header stamps [s] of the odometry and the reference the tick flew on (0: none)
  double odometry_stamp_s = 0.0, reference_stamp_s = 0.0;
  double odometry_age_ms = -1.0;  ///< status: the measurement's age at the tick (-1: none)
  long number = 0;                ///< status: `ticks`, the node's tick count (1 = its first tick)
  long safe_ticks = 0;            ///< status: `safe_ticks` up to this tick
};

/// A bag's messages in receipt order (the bag's record times), and its ticks.
struct RecordedFlight {
  struct Odometry {
    double received_s;  ///< [s] ROS time the recorder received it
    nav_msgs::Odometry msg;
  };
  struct Reference {
    double received_s;
    bool is_setpoint;
    trajectory_msgs::MultiDOFJointTrajectory trajectory;
    geometry_msgs::PoseStamped setpoint;
  };
  std::vector<Odometry> odometry;
  std::vector<Reference> references;  ///< trajectories and setpoints, interleaved
  std::vector<RecordedTick> ticks;    ///< sorted by stamp
  std::string controller;             ///< npe/status's `controller`, "" without status
  std::string tick_source;            ///< "npe/status", "command/wrench" or "200 Hz"
  long status_ignored = 0;            ///< status messages of another definition (not read)
  /// The first recorded tick was not the controller's first flying one (npe/status: ticks
  /// and safe_ticks): the table and the disturbance estimate it had then are not in the bag,
  /// and the replay starts from an empty table (or table_in) and a zero estimate.
  bool starts_mid_flight = false;
  /// Recorded worker jobs (npe/status only): the index in `ticks` of the tick that posted
  /// each, and its latency [ticks] to the tick that took its result (element_added, or
  /// nlp_running fell).
  std::vector<long> job_posted_at;
  std::vector<int> job_latency_ticks;
};

/// Reads `path`. @throws std::runtime_error with one line: not a readable bag, no
/// odometry in it. A status topic of another message definition is ignored (as absent).
RecordedFlight readFlight(const std::string& path, const ReplayTopics& topics = ReplayTopics());

struct ReplayOptions {
  std::string controller;  ///< npe | lmpc | pd | nmpc; "" = the bag's (npe without status)
  std::string table_in;    ///< npe: table file loaded before the first tick ("" = empty)
  /// NPE: an element is delivered this many ticks after its job was posted; < 0: the
  /// recorded latency of the flight's job posted at the same tick, else the median of the
  /// recorded latencies (2 without any).
  int latency_ticks = -1;
  SupervisorSettings supervision;     ///< the node's odometry_timeout, hover_hold_time
  OdometryConvention convention;      ///< the node's world_frame, body_frame, twist frame
  double max_reference_jump_m = 5.0;  ///< the node's max_reference_jump [m]
  /// The observer is updated with the recorded command of the previous tick (what the
  /// vehicle held) rather than the replayed one. Off, a replayed command that differs
  /// once leaves a lasting offset between command and estimate.
  bool observe_recorded_commands = true;
};

/// One replayed tick beside the recorded one.
struct ReplayedTick {
  double t_s = 0.0;  ///< [s] from the first tick's start
  RecordedTick recorded;
  ControlMode mode = ControlMode::kNoOdometry;
  int id = kBaselineId;  ///< controller id (ControlReport::controller_id)
  Vector4 u = Vector4::Zero();
  double query_ms = 0.0, intermediate_ms = 0.0, control_step_ms = 0.0;
  bool job_posted = false, element_added = false;
  int table_size = 0;
  bool odometry_matched = false;   ///< the odometry was found by the status's state
  bool reference_matched = false;  ///< the reference in effect was chosen by the status's r1
  Eigen::Vector3d position = Eigen::Vector3d::Zero();   ///< the state flown on [m]
  Eigen::Vector3d reference = Eigen::Vector3d::Zero();  ///< r1 [m]
  Vector6 d = Vector6::Zero();  ///< the disturbance estimate given to the controller
};

struct ReplayResult {
  std::string controller;
  int latency_ticks = 0;              ///< the fixed delivery delay, or -1: the recorded ones
  int median_latency_ticks = 0;       ///< the recorded latencies' median (2 without any)
  long jobs_at_recorded_latency = 0;  ///< jobs posted where the flight posted one (latency < 0)
  long jobs_at_median_latency = 0;    ///< other jobs (latency < 0)
  std::vector<ReplayedTick> ticks;
  long odometry_matched = 0;  ///< ticks whose odometry was found (by stamp or state)
  long odometry_made = 0;  ///< ticks whose stamped odometry was not in the bag: made of the status
  double rate_hz = 0.0;    ///< the node's rate, from the ticks' stamps (npe/status)
  long reference_matched = 0;  ///< ticks whose reference was chosen by r1
  int table_size_start = 0, table_size_end = 0;
  long elements_added = 0, nlp_solves = 0;
};

/// Replays `flight`. @throws std::invalid_argument / std::runtime_error (one line) on a bad
/// controller name or settings, or a refused table_in.
ReplayResult replayFlight(const RecordedFlight& flight, const NpeSettings& settings,
                          const ReplayOptions& options);

/// Replayed against recorded commands, over the ticks with a recorded command.
struct ReplayComparison {
  long ticks = 0;                            ///< compared ticks
  Vector4 rms_difference = Vector4::Zero();  ///< [N, N m] per axis F, tau_x, tau_y, tau_z
  Vector4 max_difference = Vector4::Zero();  ///< [N, N m] max |u - u_recorded|
  Vector4 rms_recorded = Vector4::Zero();    ///< [N, N m] rms of the recorded command
  long same_id = -1;  ///< ticks with the recorded controller id (-1: no status)
  /// The rms difference over the ticks with the same / another id than recorded.
  Vector4 rms_same_id = Vector4::Zero(), rms_other_id = Vector4::Zero();
  long identical = 0;  ///< ticks whose command equals the recorded one to 1e-9
};
ReplayComparison compareReplay(const ReplayResult& result);

}  // namespace npe

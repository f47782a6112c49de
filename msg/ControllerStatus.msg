# Status of npe_controller, published once per control tick on npe/status.
std_msgs/Header header
# id of the controller that produced this tick's command: 0 = an intermediate controller
# (the newest element's local QP or the linear MPC about hover), >= 1 = id of the table
# element whose affine law was applied, -1 = baseline controller
int32 active_id
uint32 table_size
bool nlp_running
# timings of this tick [ms]; 0 where the component did not run in this tick
float64 query_ms
float64 intermediate_ms
float64 control_step_ms
# timings of the last worker job [ms]
float64 nlp_ms               # 0 if no NLP was solved (a neighbouring region's law, table.neighbour_regions)
float64 local_qp_ms
float64 add_element_ms
uint64 deadline_misses       # ticks that ended after the next tick's deadline (skipped, not burst)
# ---- added by the ROS layer (npe_controller) ----
# mode of this tick: why the command is what it is
uint8 MODE_CONTROL=0         # the controller ran on valid odometry
uint8 MODE_NO_ODOMETRY=1     # no valid odometry yet: zero thrust
uint8 MODE_STALE_HOVER=2     # odometry stale/invalid, recently valid: hover thrust, zero moments
uint8 MODE_STALE_ZERO=3      # odometry stale/invalid for longer than hover_hold_time: zero thrust
uint8 mode
# the controller's name: npe, lmpc, pd or nmpc
string controller
# counters since start (ticks of the query thread)
uint64 ticks
uint64 table_ticks           # ticks served by a table element
uint64 near_ticks            # of those, misses flown by a nearly valid element (validity.near_eps)
uint64 intermediate_ticks    # ticks served by an intermediate controller (id 0)
uint64 local_intermediate_ticks  # of those, flown by the newest element's local QP
                             # (intermediate.local_qp; the others by the linear MPC)
uint64 safe_ticks            # ticks with a safe command (mode != MODE_CONTROL)
uint64 jobs_posted           # worker jobs started
uint64 elements_added
uint64 nlp_failures          # = job_failures, under the name outside checks read: NOT the NLP
                             # failures alone (those are nlp_rejections)
uint64 job_failures          # worker jobs that made no element: nlp_rejections + build_failures
uint64 nlp_rejections        # jobs whose NLP was not accepted (failed, or refused by the checks)
uint64 build_failures        # jobs whose NLP was accepted but whose element was not made
uint64 bad_odometry          # odometry messages refused (the sum of the odometry_* below)
uint64 bad_reference         # reference/setpoint messages refused (the sum of reference_*)
# refused messages by reason (README "Bad input and safe behaviour")
uint64 odometry_non_finite
uint64 odometry_bad_quaternion   # | |q| - 1 | > 0.01
uint64 odometry_wrong_frame      # header.frame_id neither empty nor world_frame
uint64 odometry_wrong_child_frame  # child_frame_id neither empty nor body_frame
uint64 odometry_stale            # stamped more than odometry_timeout ago
uint64 odometry_future_stamp     # stamped more than odometry_timeout ahead of now
uint64 odometry_time_backwards   # stamped before the last accepted odometry
uint64 reference_empty           # no points, or a point without transforms
uint64 reference_non_finite
uint64 reference_out_of_range    # |position| > 1e6 m or |velocity| > 100 m/s
uint64 reference_time_not_increasing
uint64 reference_wrong_frame
uint64 reference_jump            # a step larger than max_reference_jump
# this tick's events
bool job_posted
bool element_added           # an element arrived at the start of this tick
bool fallback                # the intermediate QP failed; its safe fallback was used
# wall time from posting the last finished job to its delivery on the query thread [ms]
float64 job_ms
# state and reference of this tick (world frame): position [m], velocity [m/s],
# attitude [roll pitch yaw] [rad]; reference r1 position [m] and yaw [rad]
float64[3] position
float64[3] velocity
float64[3] attitude
float64[3] reference_position
float64 reference_yaw
# command of this tick [F tau_x tau_y tau_z] [N, N m] (also on command/wrench)
float64[4] command
# query thread timing [ms]: the previous tick's duration and the longest since start (state
# check, controller, status, publishing); how late after its deadline this tick woke up, and
# the latest wake-up since start (scheduling latency)
float64 last_tick_ms
float64 worst_tick_ms
float64 wakeup_late_ms
float64 worst_wakeup_late_ms
# disturbance estimate of this tick, as passed to the controller (DisturbanceObserver; 0
# while the observer is disabled or just reset; also on npe/disturbance): external force
# [N] in the WORLD frame, external torque [N m] in the BODY frame
float64[3] disturbance_force
float64[3] disturbance_torque
# thrust effectiveness the observer estimated (achieved / commanded thrust; 1 until
# estimated): command/wrench's thrust is the controller's divided by it
float64 thrust_effectiveness
uint64 observer_rejections   # observer updates refused since start (non-finite, time, gap)
uint64 refinements           # worker jobs posted to refine a hold served by an inexact law
uint64 backfills             # worker jobs posted for a tick missed while the worker was busy
uint64 region_elements       # elements made without an NLP: a neighbouring region's law of an
                             # element's local QP (table.neighbour_regions)
# header stamps of the messages this tick flew on (0 before any, or when the message had
# none): the odometry whose state it used, and the reference or setpoint in effect. A replay
# (npe_replay) feeds exactly these.
time odometry_stamp
time reference_stamp
# [ms] age of that odometry's measurement at this tick (from its stamp, on the tick's clock),
# over which the controller's state is predicted; -1 before any valid odometry
float64 odometry_age_ms

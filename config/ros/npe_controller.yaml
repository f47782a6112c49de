# Parameters of the npe_controller node (private namespace ~). Loaded by launch/sim_common.launch;
# launch arguments override controller, table_in and table_out. Keys not listed here, values of
# the wrong type and values outside the given range stop the node with a one-line error.
controller: npe          # npe | lmpc | pd | nmpc. nmpc solves the NLP inside the 200 Hz thread
                         # and cannot keep the rate (it is the offline ideal; see npe_eval)
config: ""               # path of the controller settings (npe.yaml); "" = <package>/config/npe.yaml
table_in: ""             # table file loaded at start ("" = start empty; a refused file: warning,
                         # empty table)
table_out: ""            # table file written at shutdown and by the npe/save_table service
                         # ("" = never saved)
rate: 200.0              # [Hz] query-thread rate (1 / control period), [1, 2000]
odometry_timeout: 0.1    # [s] odometry older than this (by receipt, or by its header stamp)
                         # is stale: safe command. > 0
hover_hold_time: 2.0     # [s] after the last valid odometry, the safe command is hover thrust
                         # with zero moments for this long, then zero thrust. >= 0
compensate_odometry_delay: true  # the controller gets the state predicted from the odometry's
                         # header stamp to the tick (the model and the commands sent since),
                         # not the state as measured (late by the estimator's transport delay)
max_reference_jump: 5.0  # [m] a reference or setpoint that asks for a step larger than this
                         # (between its samples, or from the reference in effect / the
                         # vehicle's position at its receipt) is refused: the last valid
                         # reference is held. > 0
marker_rate: 5.0         # [Hz] npe/markers publishing rate, (0, 100]
path_rate: 10.0          # [Hz] npe/predicted_path and npe/reference_path publishing rate,
                         # (0, 100]
path_length: 5000        # flown-path samples kept for the markers (50 per second), [2, 1e6]
world_frame: world       # frame of odometry, references, markers and status: messages stamped
                         # with another frame_id are refused ("" and "/world" are accepted)
body_frame: base_link    # frame of command/wrench, and the odometry's child_frame_id: odometry
                         # of another child frame is refused ("" and "/base_link" are accepted)
odometry_twist_frame: child  # child | world: frame of the odometry's twist (linear and angular).
                         # child = child_frame_id (body_frame), as nav_msgs/Odometry defines it
                         # and mavros, robot_localization, RotorS and quadrotor_sim publish it;
                         # world = world_frame, for an estimator that publishes a world-frame twist
realtime_priority: 0     # SCHED_FIFO priority of the query thread, [0, 99]; 0 = normal
                         # scheduling (needs root or CAP_SYS_NICE; refused: a warning)
# /diagnostics (diagnostic_msgs/DiagnosticArray, once a second): levels of its items. Counts
# are per report (per second); a value out of range, or an ERROR threshold on the better side
# of its WARN threshold, stops the node with a one-line error.
diag_rate_warn: 0.95           # [x rate] control rate below this fraction of `rate`: WARN, [0, 1]
diag_rate_error: 0.8           # [x rate] ... ERROR, [0, 1], <= diag_rate_warn
diag_misses_warn: 1            # deadline misses per report from which WARN, [1, 1e6]
diag_misses_error: 20          # ... ERROR, [1, 1e6], >= diag_misses_warn
diag_odometry_age_warn: 0.05   # [s] valid odometry older than this while flying: WARN,
                               # (0, odometry_timeout]; stale (older than odometry_timeout,
                               # or refused): ERROR, whatever this is
diag_bad_input_warn: 1         # refused odometry + reference messages per report from which
                               # WARN, [1, 1e6]
diag_bad_input_error: 50       # ... ERROR, [1, 1e6], >= diag_bad_input_warn
diag_hit_rate_warn: 0.0        # npe: share of the report's controlled ticks served by the
                               # table below which WARN, [0, 1]; 0 = never (an empty table
                               # starts at 0)
diag_nlp_p99_warn: 100.0       # [ms] p99 of the last 100 jobs' NLP times above which WARN, > 0
diag_nlp_p99_error: 500.0      # [ms] ... ERROR, > 0, >= diag_nlp_p99_warn (500 ms =
                               # nlp.time_limit_s: solves cut off)
diag_nlp_failures_warn: 0.25   # share of the last 100 jobs without an element (NLP or element
                               # refused) from which WARN, once 4 finished, [0, 1]
diag_nlp_failures_error: 0.75  # ... ERROR, [0, 1], >= diag_nlp_failures_warn

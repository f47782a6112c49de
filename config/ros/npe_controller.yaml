# Parameters of the npe_controller node (private namespace ~). Loaded by launch/sim_common.launch;
# launch arguments override controller, table_in and table_out.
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
marker_rate: 5.0         # [Hz] npe/markers publishing rate, > 0
path_length: 5000        # flown-path samples kept for the markers (50 per second), >= 2
world_frame: world       # frame of odometry, markers and status
body_frame: base_link    # frame of command/wrench
realtime_priority: 0     # SCHED_FIFO priority of the query thread, [0, 99]; 0 = normal
                         # scheduling (needs root or CAP_SYS_NICE; refused: a warning)

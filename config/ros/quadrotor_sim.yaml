# Parameters of the quadrotor_sim node (private namespace ~). Unknown keys, wrong types and
# values out of range stop the node with a one-line error.
scenario: ""             # scenario file: start pose and `sim:` block (plant mismatch, drag, wind,
                         # odometry noise); set by the launch file; "" = takeoff_land.yaml
config: ""               # controller settings whose model.urdf gives the vehicle; "" = package's npe.yaml
rate: 200.0              # [Hz] simulation step and odometry rate (real time), [10, 5000]
command_timeout: 0.1     # [s] no command/wrench for this long: rotors off (zero wrench), > 0
marker_rate: 10.0        # [Hz] vehicle/markers (body and rotors for rviz), (0, 100]
seed: 0                  # odometry noise seed, >= 0
world_frame: world       # odometry header.frame_id, tf parent
body_frame: base_link    # odometry child_frame_id (its twist is in this frame), tf child
odometry_delay: -1.0     # [s] transport delay of the odometry (published this long after its
                         # measurement, stamped with the measurement time), [0, 0.1];
                         # -1 = the scenario's sim.odometry_delay_s
# Global /use_sim_time: true makes the node publish /clock (sim time = 1 s + plant time).
realtime_priority: 0     # SCHED_FIFO priority of the stepping loop, [0, 99]; 0 = normal scheduling

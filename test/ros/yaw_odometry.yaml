# Flight of the yaw_odometry rostest: take-off, then four setpoints that each change the
# heading by 1.5-3 rad while the vehicle moves 1 m, so that the vehicle translates at yaws
# far from 0 (where a body-frame and a world-frame twist differ most: 1.5 rad apart, a
# velocity read in the wrong frame is off by 1.4 times the speed). The last turn goes the
# short way across +-pi. No odometry noise: the rostest compares the recorded twist with
# finite differences of the recorded positions. 1 s start delay (the rostest's player) +
# 24 s of setpoints.
name: yaw_odometry
duration: 24.0                      # simulated seconds
start: { position: [0.0, 0.0, 0.0], yaw: 0.0 }   # on the ground
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 4.0 }    # take off
    - { position: [1.0, 0.0, 1.5], yaw: 1.5, hold: 5.0 }    # 1.5 rad + 1 m in x
    - { position: [1.0, 1.0, 1.5], yaw: 3.0, hold: 5.0 }    # 1.5 rad + 1 m in y
    - { position: [0.0, 1.0, 1.5], yaw: -2.5, hold: 5.0 }   # across +-pi (0.78 rad) + 1 m in -x
    - { position: [0.0, 0.0, 1.5], yaw: 0.5, hold: 5.0 }    # 3.0 rad back + 1 m in -y
  repeat: 1
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

# Flight of the replay rostest: take off, a lateral step with a turn, a step back and up,
# so that every axis of the command moves (a vertical flight leaves the torques at zero).
# 4 s start delay (the rostest's player) + 10 s of setpoints; the bag is 14 s long.
name: replay
duration: 10.0                      # simulated seconds
start: { position: [0.0, 0.0, 0.0], yaw: 0.0 }   # on the ground
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [0.0, 0.0, 1.0], yaw: 0.0, hold: 3.0 }    # take off
    - { position: [1.0, 0.5, 1.0], yaw: 0.8, hold: 3.5 }    # 1.1 m sideways, 0.8 rad turn
    - { position: [0.0, 0.0, 1.3], yaw: 0.0, hold: 3.5 }    # back, 0.3 m up
  repeat: 1
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

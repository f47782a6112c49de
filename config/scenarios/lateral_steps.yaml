# Lateral steps: horizontal setpoint steps of 1.5-2.5 m in x, in y and diagonally, at a
# constant 1.5 m altitude and yaw 0. A 2.5 m step asks for more than the tilt bound
# (|roll|, |pitch| <= 0.6 rad) can give at first, so the controllers' constraints shape
# the transient; |vx|, |vy| <= 3.5 m/s is approached but not needed. Each 6 s hold
# leaves about 3 s of steady hover after the move.
# Programme: 6 points * 6 s = 36 s; the vehicle starts hovering at the origin.
name: lateral_steps
duration: 36.0                      # simulated seconds
start: { position: [0.0, 0.0, 1.5], yaw: 0.0 }    # hovering (npe_eval: z > 0 = hover)
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [2.5, 0.0, 1.5], yaw: 0.0, hold: 6.0 }    # x +2.5 m
    - { position: [2.5, 1.5, 1.5], yaw: 0.0, hold: 6.0 }    # y +1.5 m
    - { position: [0.5, 1.5, 1.5], yaw: 0.0, hold: 6.0 }    # x -2.0 m
    - { position: [0.5, -1.0, 1.5], yaw: 0.0, hold: 6.0 }   # y -2.5 m
    - { position: [-1.5, 1.0, 1.5], yaw: 0.0, hold: 6.0 }   # diagonal, -2.0 / +2.0 m
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 6.0 }    # home, +1.5 / -1.0 m
  repeat: 1
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

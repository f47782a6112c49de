# Heavy mismatch: setpoints flown by a plant that differs from the controller's model in
# every way the simulator offers: 30 % heavier (2.0 N more weight than the model knows),
# 20 % more inertia, a 2 m/s diagonal wind through 0.15 N per m/s of drag (0.3 N, a
# constant push the model lacks), a 30 ms motor lag and light odometry noise. Without an
# offset estimate the controllers hold each setpoint with a steady-state error; this is
# the flight on which a disturbance observer must bring it under 1 cm. Holds of 8 s
# leave about 5 s after each move for the error to settle.
# Programme: 4 points * 8 s = 32 s; the vehicle starts hovering at the first position.
name: heavy_mismatch
duration: 32.0                      # simulated seconds
start: { position: [0.0, 0.0, 1.5], yaw: 0.0 }    # hovering (npe_eval: z > 0 = hover)
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 8.0 }    # hold the start
    - { position: [1.0, -1.0, 2.0], yaw: 0.5, hold: 8.0 }   # up, sideways, turned
    - { position: [-1.0, 0.5, 1.2], yaw: -0.8, hold: 8.0 }  # down, across the wind
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 8.0 }    # back to the start
  repeat: 1
sim:
  mass_scale: 1.3                   # plant mass = 1.3 * URDF mass (0.884 kg)
  inertia_scale: 1.2                # plant inertia = 1.2 * URDF inertia
  motor_time_constant: 0.03         # s
  drag: [0.15, 0.15, 0.15]          # N per m/s on the air-relative velocity
  wind: [1.6, 1.2, 0.0]             # m/s, 2 m/s from the south-west
  odometry_noise: { position: 0.001, velocity: 0.005, attitude: 0.001, rate: 0.005 }   # std devs

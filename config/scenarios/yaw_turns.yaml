# Yaw turns: large heading changes at 1.5 m altitude, some combined with small position
# moves, so that yaw couples into the position loop (the thrust direction is rotated while
# the vehicle translates). Yaw steps of +1.5, +1.5, +0.78 (3.0 -> -2.5 rad goes the short
# way across +-pi), +3.0, -2.0 and +1.5 rad. With |tau_z| <= 0.1 N m and Izz = 0.012
# kg m^2 a 3 rad turn takes about 1.2 s bang-bang, so each 6 s hold leaves time to settle.
# Programme: 6 points * 6 s = 36 s; the vehicle starts hovering at the first position.
name: yaw_turns
duration: 36.0                      # simulated seconds
start: { position: [0.0, 0.0, 1.5], yaw: 0.0 }    # hovering (npe_eval: z > 0 = hover)
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [0.0, 0.0, 1.5], yaw: 1.5, hold: 6.0 }    # turn on the spot
    - { position: [0.5, 0.0, 1.5], yaw: 3.0, hold: 6.0 }    # turn + 0.5 m in x
    - { position: [0.5, 0.5, 1.5], yaw: -2.5, hold: 6.0 }   # across +-pi, + 0.5 m in y
    - { position: [0.0, 0.5, 1.8], yaw: 0.5, hold: 6.0 }    # 3.0 rad back, x and z move
    - { position: [0.0, 0.0, 1.5], yaw: -1.5, hold: 6.0 }   # 2.0 rad, back down
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 6.0 }    # turn on the spot to 0
  repeat: 1
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s: a little air resistance the model lacks
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

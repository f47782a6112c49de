# Not a training flight: setpoints that mix the shipped flights' motions (lateral steps of
# lateral_steps, heading changes of yaw_turns, altitude changes of takeoff_land), at points
# and in combinations none of them visits: diagonal steps with a climb or a descent, turns
# made while translating, a step at a yaw of -1 rad. For measuring a table pre-trained on
# config/scenarios/ (doc/measurements.md "Pre-trained tables"); compare_controllers --all
# does not fly it.
# Programme: 8 points * 5 s = 40 s; the vehicle starts hovering at (0, 0, 1.2).
name: mixed_setpoints
duration: 40.0                      # simulated seconds
start: { position: [0.0, 0.0, 1.2], yaw: 0.0 }    # hovering (npe_eval: z > 0 = hover)
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [1.8, 0.6, 1.6], yaw: 0.0, hold: 5.0 }    # diagonal step with a climb
    - { position: [1.8, 0.6, 1.6], yaw: 1.2, hold: 5.0 }    # turn on the spot
    - { position: [0.3, -0.9, 1.3], yaw: 1.2, hold: 5.0 }   # diagonal at yaw 1.2, descent
    - { position: [0.3, -0.9, 1.3], yaw: -1.0, hold: 5.0 }  # 2.2 rad back
    - { position: [-1.7, 0.4, 1.9], yaw: -1.0, hold: 5.0 }  # step at yaw -1, climb
    - { position: [-0.5, 1.2, 1.4], yaw: 0.6, hold: 5.0 }   # turn while translating
    - { position: [1.0, 1.2, 1.0], yaw: 0.6, hold: 5.0 }    # x step, descent
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 5.0 }    # home
  repeat: 1
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

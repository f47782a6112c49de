# Takeoff and landing: repeated 1.5 m altitude steps from the ground (the paper's
# Fig. 2-4 experiment). 8 cycles of 6.5 s up + 6.5 s down = 104 s, i.e. 20,800 control
# ticks at 200 Hz. With |vz| <= 1 m/s a climb takes about 2 s, so each hold leaves time
# to settle. The vehicle starts at rest on the ground (z = 0).
name: takeoff_land
duration: 104.0                     # simulated seconds
start: { position: [0.0, 0.0, 0.0], yaw: 0.0 }
reference:
  type: setpoints                   # piecewise constant, velocity 0
  points:
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 6.5 }   # take off to 1.5 m
    - { position: [0.0, 0.0, 0.0], yaw: 0.0, hold: 6.5 }   # land
  repeat: 8
sim:
  mass_scale: 1.0                   # plant mass = URDF mass * mass_scale
  inertia_scale: 1.0                # plant inertia = URDF inertia * inertia_scale
  motor_time_constant: 0.02         # s, first-order lag of each rotor's thrust
  drag: [0.0, 0.0, 0.0]             # linear drag, N per m/s, world axes
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }   # std devs

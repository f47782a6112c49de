# Plant of the observer_mismatch rostest: the vehicle differs from the controller's model by
# 30 % more mass (0.68 kg -> 0.884 kg: 2.0 N of weight the model does not know) and a 2 m/s
# wind through 0.15 N per m/s of drag (a constant push of 0.3 N, about (0.24, 0.18) N). The
# rostest sends the setpoint (0, 0, 1.5) itself; the reference below is not played (only
# the simulator reads this file: start pose and `sim:` block).
name: observer_mismatch
duration: 30.0                      # simulated seconds (not used by quadrotor_sim)
start: { position: [0.0, 0.0, 0.0], yaw: 0.0 }   # on the ground
reference:
  type: setpoints
  points:
    - { position: [0.0, 0.0, 1.5], yaw: 0.0, hold: 30.0 }
sim:
  mass_scale: 1.3                   # plant mass = 1.3 * URDF mass
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s, as in takeoff_land
  drag: [0.15, 0.15, 0.15]          # N per m/s on the air-relative velocity
  wind: [1.6, 1.2, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

# Line laps: a 6 m line at 1.5 m altitude flown there and back once per speed, at
# 0.6, 1.2, 1.8, 2.4 and 3.0 m/s (|vx| <= 3.5 m/s in the shipped controller config, so
# every lap is feasible). The reference hovers at `a` for `lead_in` seconds (take-off
# from the ground below a), then each lap moves at constant speed a -> b -> a with a
# hover of `pause` seconds at each end. The reference velocity jumps at the ends: it is
# a reference, not a flyable trajectory; the controllers' constraints shape the flight.
# Programme: 3 + sum(2 * 6 / v) + 5 * 2 * 1.0 = 58.7 s; duration leaves 3.3 s of hover.
name: line_laps
duration: 62.0                      # simulated seconds
start: { position: [-3.0, 0.0, 1.5], yaw: 0.0 }   # hovering at a (npe_eval: z > 0 = hover)
reference:
  type: line_laps
  a: [-3.0, 0.0, 1.5]               # m, start and end of each lap
  b: [3.0, 0.0, 1.5]                # m, turning point
  speeds: [0.6, 1.2, 1.8, 2.4, 3.0] # m/s, one there-and-back lap per entry
  yaw: 0.0                          # rad, constant
  pause: 1.0                        # s, hover at each end of a leg
  lead_in: 3.0                      # s, hover at a before the first lap
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s: a little air resistance the model lacks
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

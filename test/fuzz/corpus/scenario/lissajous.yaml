# Lissajous figure in 3-D around (0, 0, 1.5) m:
#   p(s) = center + amplitude .* sin(2 pi frequency s + phase),  s = t - lead_in,
# with the analytic velocity. Frequencies 0.2 / 0.3 / 0.1 Hz repeat every 10 s. Peak
# speeds 1.9 m/s (x), 1.9 m/s (y), 0.19 m/s (z); peak accelerations 2.4 and 3.6 m/s^2,
# well inside what |roll|, |pitch| <= 0.6 rad allow (about 6.7 m/s^2). The reference
# hovers at p(0) for `lead_in` seconds first (take-off from the ground below it).
name: lissajous
duration: 33.0                      # simulated seconds: lead-in + 3 periods
start: { position: [0.0, 0.0, 0.0], yaw: 0.0 }
reference:
  type: lissajous
  center: [0.0, 0.0, 1.5]           # m
  amplitude: [1.5, 1.0, 0.3]        # m
  frequency: [0.2, 0.3, 0.1]        # Hz
  phase: [0.0, 0.0, 0.0]            # rad: p(0) = center
  yaw: 0.0                          # rad, constant
  lead_in: 3.0                      # s, hover at p(0) before the figure starts
sim:
  mass_scale: 1.05                  # the plant is 5 % heavier than the model
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.3, 0.0, 0.0]             # m/s, a light breeze along +x
  odometry_noise: { position: 0.002, velocity: 0.01, attitude: 0.002, rate: 0.01 }   # std devs

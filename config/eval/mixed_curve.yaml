# Not a training flight: a Lissajous curve between the shipped lissajous and figure8_fast
# (amplitudes 2.0 / 1.2 / 0.25 m, 0.15 / 0.3 / 0.15 Hz: a figure-8 that climbs and sinks),
# at speeds and tilts neither visits (peak 1.9 m/s in x, 2.3 m/s in y, about 4.3 m/s^2 in y).
# For measuring a table pre-trained on config/scenarios/ (doc/measurements.md "Pre-trained tables").
name: mixed_curve
duration: 30.0                      # simulated seconds: lead-in + 4 periods of x
start: { position: [0.0, 0.0, 1.5], yaw: 0.0 }    # hovering at p(0) (npe_eval: z > 0 = hover)
reference:
  type: lissajous
  center: [0.0, 0.0, 1.5]           # m
  amplitude: [2.0, 1.2, 0.25]       # m
  frequency: [0.15, 0.3, 0.15]      # Hz
  phase: [0.0, 0.0, 0.0]            # rad: p(0) = center
  yaw: 0.0                          # rad, constant
  lead_in: 3.0                      # s, hover at p(0) before the figure starts
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

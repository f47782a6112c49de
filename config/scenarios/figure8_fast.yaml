# Fast figure 8: a Lissajous curve with frequency ratio 1:2 (x:y) at 1.5 m altitude,
#   p(s) = center + amplitude .* sin(2 pi frequency s + phase),  s = t - lead_in,
# x = 2.5 cos(2 pi 0.2 s), y = 0.9 sin(2 pi 0.4 s): one 5 s period per figure. Peak
# speeds 3.14 m/s (x; bound 3.5) and 2.26 m/s (y); peak accelerations 3.9 m/s^2 (x) and
# 5.7 m/s^2 (y), i.e. about 0.53 rad of roll against the 0.6 rad bound (g tan 0.6 = 6.7
# m/s^2), plus the drag. (Amplitude [2.0, 1.0] at 0.25 / 0.5 Hz would ask for 9.9 m/s^2 in
# y, beyond what the tilt bound allows.) The x phase of pi/2 starts the figure at its
# right end, where only y moves (the reference velocity jumps from 0 to 2.26 m/s there).
name: figure8_fast
duration: 28.0                      # simulated seconds: lead-in + 5 periods
start: { position: [2.5, 0.0, 1.5], yaw: 0.0 }    # hovering at p(0) (npe_eval: z > 0 = hover)
reference:
  type: lissajous
  center: [0.0, 0.0, 1.5]           # m
  amplitude: [2.5, 0.9, 0.0]        # m
  frequency: [0.2, 0.4, 0.0]        # Hz: x:y = 1:2
  phase: [1.5707963267948966, 0.0, 0.0]   # rad: p(0) = center + (2.5, 0, 0)
  yaw: 0.0                          # rad, constant
  lead_in: 3.0                      # s, hover at p(0) before the figure starts
sim:
  mass_scale: 1.0
  inertia_scale: 1.0
  motor_time_constant: 0.02         # s
  drag: [0.1, 0.1, 0.1]             # N per m/s
  wind: [0.0, 0.0, 0.0]             # m/s
  odometry_noise: { position: 0.0, velocity: 0.0, attitude: 0.0, rate: 0.0 }

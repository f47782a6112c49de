name: &n anchors
duration: 10.5
start: {position: &p [1, 2, 0]}
reference:
  type: lissajous
  center: *p
  amplitude: [0, 1.0e2, -3]
  frequency: [100, 0, 0.5]
  phase: [-1, 1, 3.14159]
sim:
  drag: [1, 0, 2.5]
  wind: [-1, 0, 30]
  odometry_noise: {position: 10, rate: 0}
  mass_scale: 0.001
  inertia_scale: 10
  motor_time_constant: 1

model: {horizon: 3, dt_s: 0.05, rk4_substeps: 4, gravity_mps2: 9.81}
weights: {q: [1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], r: [1, 1, 1, 1], terminal_cost: false}
bounds: {thrust_min_weight: 0, thrust_max_weight: 1.5, velocity_max_mps: [1, 1, 1]}
table: {max_size: 1}
intermediate: {horizon: 3, slack_linear: 0}
pd: {max_tilt_rad: 1.5}

model: {horizon: 50, dt_s: 0.2, rk4_substeps: 20}
weights: {q: [0,0,0,0,0,0,0,0,0,0,0,0]}

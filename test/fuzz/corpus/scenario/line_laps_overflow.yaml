name: x
duration: 10
reference: {type: line_laps, a: [-1e308, 0, 1], b: [1e308, 0, 1], speeds: [1]}

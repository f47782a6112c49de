name: s
duration: 1
reference: {type: setpoints, points: [{position: [0, 0, 1], hold: 1}]}

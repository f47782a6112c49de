name: x
duration: 10
reference: {type: setpoints, points: [{position: [1e308, 0, 1], hold: 1}]}
start: {position: [-1e308,0,0]}

name: bad
duration: -1
? [complex, key]
: 1
reference: {type: circle, points: []}
sim: ~

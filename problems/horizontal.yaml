# A horizontal arm (gravity 0, e.g. a SCARA): only inertia to fight.
name: horizontal
arm: {lengths: [0.8, 0.6], masses: [2.0, 1.0], gravity: 0.0, actuation: absolute}
start: {xy: [1.1, 0.3], elbow: positive}
goal: {xy: [-0.5, 0.9], elbow: negative}
duration: 0.8

# The basic reach with joint speeds capped below the unconstrained peak (~7.4 rad/s).
name: velocity_limited
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
limits:
  velocity: [6.0, 5.0]
  elbow: [0.1, 3.0]

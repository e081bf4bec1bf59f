# The basic reach with motors too weak for the unconstrained optimum (peak ~14 N m):
# the limit is active over part of the motion.
name: torque_limited
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
limits:
  torque: [11.0, 11.0]

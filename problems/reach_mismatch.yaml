# The basic reach replayed on a plant 30% heavier than planned, pushed by a
# 5 N sideways pulse at 0.4 s, with springs of increasing stiffness.
name: reach_mismatch
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
tracking:
  rate_hz: 1000
  settle: 1.0
  plant: {masses: [1.3, 1.3]}
  disturbance: {force: [5.0, 0.0], start: 0.4, duration: 0.05}
  controllers:
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: true, gravity_compensation: true}
    - {kind: virtual-spring, stiffness: 1600, damping: 80, feedforward: true, gravity_compensation: true}
    - {kind: virtual-spring, stiffness: 6400, damping: 160, feedforward: true, gravity_compensation: true}
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: false, gravity_compensation: true}
    - {kind: joint-pd, kp: [200, 200], kd: [20, 20], feedforward: true}
    - {kind: computed-torque, kp: 100, kd: 20}

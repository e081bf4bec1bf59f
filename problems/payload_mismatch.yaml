# The basic reach planned for the bare arm, tracked while the arm carries an
# unplanned 0.5 kg load at its tip (tracking.plant.payload): the classic
# robustness test of tracking. The plan, and so every feedforward, knows
# nothing of the load; the README's tracking table shows what each controller
# makes of it, beside the exact model (problems/reach.yaml: the same reach,
# controllers and settling time). To plan for a known load, put it in
# arm.payload instead.
name: payload_mismatch
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
tracking:
  rate_hz: 1000
  plant: {payload: {mass: 0.5}}
  controllers:
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: true, gravity_compensation: true}
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: false, gravity_compensation: true}
    - {kind: joint-pd, kp: [200, 200], kd: [20, 20], feedforward: true}
    - {kind: computed-torque, kp: 100, kd: 20}

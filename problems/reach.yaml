# The basic reach: a 1 m + 1 m arm under gravity, from low right to high left in 1 s.
name: reach
arm:
  lengths: [1.0, 1.0]      # [m]
  masses: [1.0, 1.0]       # [kg]
  gravity: 9.81            # [m/s^2] along -y
  actuation: absolute
start:
  xy: [1.2, -0.6]
  elbow: positive
goal:
  xy: [-0.4, 1.3]
  elbow: positive
duration: 1.0
transcription:
  method: hermite-simpson
  intervals: 50
tracking:
  rate_hz: 1000
  controllers:
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: true, gravity_compensation: true}
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: false, gravity_compensation: true}
    - {kind: joint-pd, kp: [200, 200], kd: [20, 20], feedforward: true}
    - {kind: computed-torque, kp: 100, kd: 20}

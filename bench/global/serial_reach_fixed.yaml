# problems/serial.yaml's arm (relative actuation, weak elbow motor) to the goal with the
# other elbow, fixed duration.
name: serial_reach_fixed
arm: {lengths: [1.0, 0.8], masses: [1.5, 1.0], gravity: 9.81, actuation: relative}
start: {xy: [1.2, -0.6], elbow: positive}
goal: {xy: [-0.4, 1.3], elbow: negative}
duration: 1.2
limits:
  torque: [40.0, 15.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

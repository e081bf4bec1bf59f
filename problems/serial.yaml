# A serial arm: shoulder motor at the base, elbow motor between the links
# (relative actuation). Torques in and out are shoulder and elbow torques.
name: serial
arm: {lengths: [1.0, 0.8], masses: [1.5, 1.0], gravity: 9.81, actuation: relative}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
limits:
  torque: [40, 15]
transcription: {method: radau, intervals: 20, degree: 3}

# Control: gravity 0, a short reach within an elbow range, fixed duration.
name: single_class_horizontal
arm: {lengths: [0.7, 0.5], masses: [1.0, 0.5], gravity: 0.0}
start: {xy: [0.9, 0.2]}
goal: {xy: [0.6, 0.7]}
duration: 0.6
limits:
  elbow: [0.3, 2.6]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

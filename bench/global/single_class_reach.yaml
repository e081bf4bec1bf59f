# Control: a short reach with an elbow range (only a = b classes) and a fixed
# duration; the base class should be the optimum, a search should stay cheap.
name: single_class_reach
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [1.0, 0.5]}
duration: 0.8
limits:
  elbow: [0.2, 2.8]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

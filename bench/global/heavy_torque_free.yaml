# A heavy, long arm with torque limits and a high price on time: from low, elbow
# negative, to high left.
name: heavy_torque_free
arm: {lengths: [1.2, 0.9], masses: [3.0, 1.5], gravity: 9.81}
start: {xy: [0.5, -1.5], elbow: negative}
goal: {xy: [-1.0, 1.2], elbow: positive}
duration: {free: true, min: 0.5, max: 6.0, guess: 1.5}
cost: {effort: 1.0, time: 10.0}
limits:
  torque: [45.0, 15.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

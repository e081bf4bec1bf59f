# Mars gravity, an obstacle, torque limits and a free duration.
name: obstacle_mars_free
arm: {lengths: [0.9, 0.9], masses: [1.0, 0.7], gravity: 3.7}
start: {xy: [1.0, -0.8], elbow: positive}
goal: {xy: [-0.9, 0.9], elbow: negative}
duration: {free: true, min: 0.4, max: 5.0, guess: 1.5}
cost: {effort: 1.0, time: 3.0}
limits:
  torque: [8.0, 4.0]
obstacles:
  - {center: [0.0, 1.1], radius: 0.25}
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

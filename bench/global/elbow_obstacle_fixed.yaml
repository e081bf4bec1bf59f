# problems/obstacle.yaml with an elbow range that allows only a = b classes.
name: elbow_obstacle_fixed
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.2
limits:
  elbow: [0.1, 3.0]
obstacles:
  - {center: [0.3, 0.45], radius: 0.2}
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

# problems/obstacle.yaml (a post in the forearm's way, both link capsules keep
# out) with an elbow range that allows only a = b classes.
name: elbow_obstacle_fixed
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81, link_radius: [0.05, 0.04]}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.2
limits:
  elbow: [0.1, 3.0]
obstacles:
  - {center: [0.1, 0.5], radius: 0.1}
collision: arm
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

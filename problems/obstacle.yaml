# A keep-out circle in the way of the direct path: the multi-start tries both sides.
name: obstacle
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.2
obstacles:
  - {center: [0.3, 0.45], radius: 0.2}

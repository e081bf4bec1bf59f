# Two keep-out circles between start and goal, fixed duration, the end effector
# alone kept out (at the goal link 1 lies across the first circle).
name: two_obstacles_fixed
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.5
obstacles:
  - {center: [0.3, 0.45], radius: 0.2}
  - {center: [-0.7, 0.6], radius: 0.25}
collision: end-effector
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

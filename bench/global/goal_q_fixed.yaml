# Start and goal given as absolute angles (no IK), torque limits, fixed duration.
name: goal_q_fixed
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {q: [-1.2, 0.3]}
goal: {q: [2.6, 3.5]}
duration: 1.5
limits:
  torque: [20.0, 10.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

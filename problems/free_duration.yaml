# Free duration: effort plus a price on time. The global search finds a swing
# with the elbow link one more turn round (class +0,+1, cost 60.3) where the
# nearest class's local optimum costs 78.1. That swing needs a fine mesh: at
# 100 intervals its torques replayed open loop miss the goal by 0.13 rad, at
# 200 by 1.5e-4 rad.
name: free_duration
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: {free: true, min: 0.3, max: 4.0, guess: 1.0}
cost: {effort: 1.0, time: 20.0}
limits:
  torque: [25, 25]
transcription: {method: hermite-simpson, intervals: 200}

# Free duration: effort plus a price on time. The global search finds a swing
# where the local multi-start's best costs 78.1: at the default seed with the
# elbow link one more turn clockwise (class +0,-1, cost 57.1, and so at --seed 2);
# --seed 1 finds one in the base class (54.4). The swing needs a fine mesh: the
# file asks for 200 intervals.
name: free_duration
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: {free: true, min: 0.3, max: 4.0, guess: 1.0}
cost: {effort: 1.0, time: 20.0}
limits:
  torque: [25, 25]
transcription: {method: hermite-simpson, intervals: 200}

# The basic arm with tight joint speed limits and a free duration up to 10 s.
name: velocity_free_window
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3], elbow: negative}
duration: {free: true, min: 0.5, max: 10.0, guess: 2.0}
cost: {effort: 1.0, time: 2.0}
limits:
  velocity: [4.0, 4.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

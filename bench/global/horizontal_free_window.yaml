# Gravity 0, a reach behind the base with the elbow flipped, free duration in a wide window.
name: horizontal_free_window
arm: {lengths: [1.0, 0.7], masses: [1.2, 0.6], gravity: 0.0}
start: {xy: [1.2, 0.4], elbow: positive}
goal: {xy: [-1.2, -0.5], elbow: negative}
duration: {free: true, min: 0.2, max: 8.0, guess: 1.0}
cost: {effort: 1.0, time: 3.0}
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

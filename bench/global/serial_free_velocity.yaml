# Serial arm with velocity limits and a free duration priced at 4 per second.
name: serial_free_velocity
arm: {lengths: [1.0, 0.8], masses: [1.5, 1.0], gravity: 9.81, actuation: relative}
start: {xy: [1.2, -0.6], elbow: positive}
goal: {xy: [-1.0, 0.8], elbow: positive}
duration: {free: true, min: 0.5, max: 6.0, guess: 1.5}
cost: {effort: 1.0, time: 4.0}
limits:
  velocity: [5.0, 6.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

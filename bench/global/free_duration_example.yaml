# The issue's example: problems/free_duration.yaml's arm and endpoints, time weight 5,
# duration free in [0.3, 4] s. Best known 20.295 (N = 100), 20.2645 (N = 400).
name: free_duration_example
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: {free: true, min: 0.3, max: 4.0, guess: 1.0}
cost: {effort: 1.0, time: 5.0}
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

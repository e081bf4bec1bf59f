# problems/horizontal.yaml at N = 60: gravity 0, elbow flips between the endpoints,
# fixed duration; several winding classes compete.
name: horizontal_classes
arm: {lengths: [0.8, 0.6], masses: [2.0, 1.0], gravity: 0.0}
start: {xy: [1.1, 0.3], elbow: positive}
goal: {xy: [-0.5, 0.9], elbow: negative}
duration: 0.8
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

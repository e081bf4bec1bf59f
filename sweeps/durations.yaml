# The effort-duration curve of the basic reach.
sweep:
  base: ../problems/reach.yaml
  name: durations
  grid:
    duration: {start: 0.5, stop: 3.0, num: 11}

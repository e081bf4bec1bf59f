# The basic reach through two via points (docs/phases.md): the end effector passes
# (1.3, 0.7) at 0.4 s, then (0.5, 1.5) moving left at 1 m/s, at a time the planner
# chooses. The horizon is split into three phases at the points.
name: via_point
arm:
  lengths: [1.0, 1.0]      # [m]
  masses: [1.0, 1.0]       # [kg]
  gravity: 9.81            # [m/s^2] along -y
start:
  xy: [1.2, -0.6]
  elbow: positive
goal:
  xy: [-0.4, 1.3]
  elbow: positive
via:
  - {xy: [1.3, 0.7], time: 0.4}              # [m], [s]
  - {xy: [0.5, 1.5], velocity: [-1.0, 0.0]}  # [m], [m/s]; its time is free
duration: 1.2
transcription:
  method: hermite-simpson
  intervals: 60            # shared by the three phases

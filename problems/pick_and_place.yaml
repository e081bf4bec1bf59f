# A pick-and-place cycle planned as one motion (docs/phases.md): from rest at home to
# the pick point in 0.8 s, rest there 0.3 s, to the place point in a time the planner
# chooses (at 20 per second of the cycle), rest 0.3 s, and back home in 1 s. Each goal
# is reached at rest; a rest (dwell) also holds the torque at the holding torque on
# both sides, so the segments are independent of each other. The local solve also
# tries each segment swung the other way: the place segment swung clockwise makes the
# cycle cost 378 where the nearest class's costs 493, and end at home turned once
# clockwise (class -1,-1): repeated, the cycle winds the joints one turn each time.
name: pick_and_place
arm:
  lengths: [1.0, 1.0]      # [m]
  masses: [1.0, 1.0]       # [kg]
  gravity: 9.81            # [m/s^2] along -y
start:
  xy: [1.2, -0.6]          # home
  elbow: positive
  hold: true
goals:
  - {xy: [1.3, 0.6], duration: 0.8, dwell: 0.3}                                          # pick
  - {xy: [-1.0, 0.9], duration: {free: true, min: 0.5, max: 2.0, guess: 1.0}, dwell: 0.3}  # place
  - {xy: [1.2, -0.6], duration: 1.0, hold: true}                                         # home again
cost:
  effort: 1.0
  time: 20.0               # [per s] of the whole cycle
transcription:
  method: hermite-simpson
  intervals: 90            # shared by the three segments

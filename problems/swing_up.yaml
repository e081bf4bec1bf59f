# A swing-up from hanging to upright with motors too weak to lift the arm
# directly (holding the upper arm level takes 14.7 N m, the limit is 12): the
# plan swings back and forth before it rises, 19.57 against the 23.29 of a
# local solve (--local). Start and goal lie
# on the vertical line through the shoulder, so the problem is mirror-symmetric:
# every motion has a mirror image of the same cost, and the global search
# screens one winding class of each mirror pair (docs/search.md).
name: swing_up
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {q: [-1.5707963267948966, -1.5707963267948966]}   # hanging [rad]
goal: {q: [1.5707963267948966, 1.5707963267948966]}      # upright
duration: 3.0
limits:
  torque: [12.0, 6.0]
transcription: {intervals: 60}

# Swing-up from hanging to upright with motors too weak to lift the arm directly
# (holding it horizontal takes ~19.6 N m at the shoulder): it has to pump. Fixed duration.
name: swingup_weak_fixed
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {q: [-1.5707963267948966, -1.5707963267948966]}
goal: {q: [1.5707963267948966, 1.5707963267948966]}
duration: 3.0
limits:
  torque: [12.0, 6.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

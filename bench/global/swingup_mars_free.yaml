# A small arm on Mars gravity with very weak motors, hanging to upright, free duration
# with a low price on time and a window up to 10 s.
name: swingup_mars_free
arm: {lengths: [0.8, 0.6], masses: [1.5, 0.8], gravity: 3.7}
start: {q: [-1.5707963267948966, -1.5707963267948966]}
goal: {q: [1.5707963267948966, 1.5707963267948966]}
duration: {free: true, min: 1.0, max: 10.0, guess: 3.0}
cost: {effort: 1.0, time: 0.5}
limits:
  torque: [2.5, 1.5]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

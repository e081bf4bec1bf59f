# A serial arm (elbow motor between the links) swinging up under weak motors, free duration.
name: swingup_serial_free
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81, actuation: relative}
start: {q: [-1.5707963267948966, -1.5707963267948966]}
goal: {q: [1.5707963267948966, 1.5707963267948966]}
duration: {free: true, min: 1.0, max: 6.0, guess: 2.5}
cost: {effort: 1.0, time: 2.0}
limits:
  torque: [15.0, 8.0]
transcription: {method: hermite-simpson, intervals: 60, solver: ipopt}

# The basic reach with motors that cannot change their torque faster than
# 60 N m/s, starting and ending at rest with the holding torque (no torque step
# for a controller at either end). Without the limit the held ends make the
# torques change at up to 4200 N m/s in the first and last intervals (effort
# 111.2); with it they ramp, and the effort rises to 132.3. At 50 N m/s this
# reach is infeasible in 1 s.
name: torque_rate
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81}
start: {xy: [1.2, -0.6], hold: true}
goal: {xy: [-0.4, 1.3], hold: true}
duration: 1.0
limits:
  torque_rate: [60, 60]   # |d tau_i / dt| <= [N m/s], motor torques
transcription: {method: hermite-simpson, intervals: 50}

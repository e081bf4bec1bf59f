# Joint ranges on the horizontal arm of horizontal.yaml. Without them the
# global search's best motion (cost 75.6) turns link 2 a whole turn further,
# to q2 = 7.47 rad; a cable that winds up cannot follow it. limits.angles keeps
# q2 within [-3.2, 4.0] rad: the search drops every class whose goal angles
# fall outside, and the ranges hold between the nodes.
name: joint_ranges
arm: {lengths: [0.8, 0.6], masses: [2.0, 1.0], gravity: 0.0, actuation: absolute}
start: {xy: [1.1, 0.3], elbow: positive}
goal: {xy: [-0.5, 0.9], elbow: negative}
duration: 0.8
limits:
  angles: [[-4.0, 4.0], [-3.2, 4.0]]   # [[q1min, q1max], [q2min, q2max]] [rad], absolute angles

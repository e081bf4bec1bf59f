# A swing from right to left under the base, above a floor, past a box.
# Without the floor the arm hangs straight down as it swings (effort 6.15).
# The floor (a wall: the half-plane below y = -1.2) makes it fold: the
# forearm turns over the top (class +0,+1 of the global search) so that both
# link capsules stay above the floor. On the way out the forearm would sweep
# through the box on the right; it touches the box and goes round it instead
# (67.04 against 65.49 without the box).
name: box_and_floor
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81, link_radius: [0.05, 0.05]}
start: {xy: [1.4, -0.3], elbow: negative}
goal: {xy: [-1.4, -0.3], elbow: positive}
duration: 1.5
obstacles:
  - {shape: wall, point: [0.0, -1.2], normal: [0.0, 1.0]}
  - {shape: box, center: [1.85, -0.05], size: [0.2, 0.3]}

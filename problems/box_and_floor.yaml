# A swing from right to left under the base, above a floor, past a box.
# Without the floor the arm hangs straight down as it swings (effort 6.15);
# the floor (a wall: the half-plane below y = -1.2) makes it fold the forearm
# so that both link capsules stay above it. The swing has two mirror-image
# optima, the forearm reaching out early or late; the tilted box on the right
# rules out the early one.
name: box_and_floor
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81, link_radius: [0.05, 0.05]}
start: {xy: [1.4, -0.3], elbow: negative}
goal: {xy: [-1.4, -0.3], elbow: positive}
duration: 1.5
obstacles:
  - {shape: wall, point: [0.0, -1.2], normal: [0.0, 1.0]}
  - {shape: box, center: [1.6, -0.8], size: [0.25, 0.25], angle: 0.4}

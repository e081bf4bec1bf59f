# A post in the way of the forearm: the end effector's own path clears it, but
# on the cheapest reach link 2 would sweep straight through it. With
# collision: arm (the default) both link capsules, of radius arm.link_radius,
# keep out, and the reach costs more (112.04) than a tip-only keep-out would (108.24).
# The global search tries both sides of the post.
name: obstacle
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0], gravity: 9.81, link_radius: [0.05, 0.04]}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.2
obstacles:
  - {center: [0.1, 0.5], radius: 0.1}
collision: arm

# A map of minimum effort over the workspace: the basic reach to every goal of
# a 21 x 21 grid, with both elbow branches (882 problems; points outside the
# reachable annulus are counted as unreachable and skipped, in one line).
sweep:
  base: ../problems/reach.yaml
  name: goal_map
  grid:
    goal.xy[0]: {start: -2.0, stop: 2.0, num: 21}
    goal.xy[1]: {start: -2.0, stop: 2.0, num: 21}
    goal.elbow: [positive, negative]

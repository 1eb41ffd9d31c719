name: gap_narrow_around
description: 'a dangerous gap (< 2R) in the middle of a barrier that leaves the walls: forced around'
units: m
bounds: [0, 0, 5, 4]
obstacles:
- polygon:
  - [1.0, 1.9]
  - [2.285, 1.9]
  - [2.285, 2.1]
  - [1.0, 2.1]
- polygon:
  - [2.715, 1.9]
  - [4.0, 1.9]
  - [4.0, 2.1]
  - [2.715, 2.1]
robot:
  start: [2.5, 0.8, 1.5708]
safety_radius: 0.22
goal: [2.5, 3.2]

name: gap_narrow
description: 'barrier with one opening of 2R - 0.01 m: no path: the opening is a dangerous gap (< 2R) and the barrier
  meets both walls'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [0.0, 1.9]
  - [1.785, 1.9]
  - [1.785, 2.1]
  - [0.0, 2.1]
- polygon:
  - [2.215, 1.9]
  - [4.0, 1.9]
  - [4.0, 2.1]
  - [2.215, 2.1]
robot:
  start: [2.0, 0.8, 1.5708]
safety_radius: 0.22
goal: [2.0, 3.2]
expect: {outcome: no_path}

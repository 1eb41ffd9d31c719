name: gap_wide
description: 'barrier with one opening of 2R + 0.01 m: the path goes through the opening (> 2R)'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [0.0, 1.9]
  - [1.775, 1.9]
  - [1.775, 2.1]
  - [0.0, 2.1]
- polygon:
  - [2.225, 1.9]
  - [4.0, 1.9]
  - [4.0, 2.1]
  - [2.225, 2.1]
robot:
  start: [2.0, 0.8, 1.5708]
safety_radius: 0.22
goal: [2.0, 3.2]

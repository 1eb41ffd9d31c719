name: trap
description: "start inside a trap of three touching rectangles (merged, \xA74.3); goal straight behind its back"
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.0, 2.4]
  - [3.0, 2.4]
  - [3.0, 2.6]
  - [1.0, 2.6]
- polygon:
  - [1.0, 1.2]
  - [1.2, 1.2]
  - [1.2, 2.4]
  - [1.0, 2.4]
- polygon:
  - [2.8, 1.2]
  - [3.0, 1.2]
  - [3.0, 2.4]
  - [2.8, 2.4]
robot:
  start: [2.0, 1.8, 1.5708]
safety_radius: 0.22
goal: [2.0, 3.4]

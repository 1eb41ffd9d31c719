name: overlapping
description: overlapping polygons and a circle overlapping a polygon
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.0, 1.5]
  - [2.0, 1.5]
  - [2.0, 2.0]
  - [1.0, 2.0]
- polygon:
  - [1.6, 1.2]
  - [2.6, 1.7]
  - [2.0, 2.6]
- circle: [2.6, 2.2, 0.35]
robot:
  start: [0.6, 3.2, -0.7484]
safety_radius: 0.22
goal: [3.4, 0.6]

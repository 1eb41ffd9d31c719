name: cup
description: "start inside a cup whose bottom faces the goal: the way out is back over the rim (\xA74.6)"
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.2, 1.0]
  - [1.4, 1.0]
  - [1.4, 2.2]
  - [2.6, 2.2]
  - [2.6, 1.0]
  - [2.8, 1.0]
  - [2.8, 2.4]
  - [1.2, 2.4]
robot:
  start: [2.0, 1.6, 1.5708]
safety_radius: 0.22
goal: [2.0, 3.4]

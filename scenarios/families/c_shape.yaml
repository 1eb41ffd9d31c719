name: c_shape
description: goal inside a C whose opening faces away from the start
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.0, 1.0]
  - [3.0, 1.0]
  - [3.0, 1.2]
  - [1.2, 1.2]
  - [1.2, 2.8]
  - [3.0, 2.8]
  - [3.0, 3.0]
  - [1.0, 3.0]
robot:
  start: [0.5, 2.0, 0.0]
safety_radius: 0.22
goal: [2.0, 2.0]

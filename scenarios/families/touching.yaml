name: touching
description: 'two squares sharing an edge and a third touching at a corner: one obstacle for the planner'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.0, 1.6]
  - [1.6, 1.6]
  - [1.6, 2.2]
  - [1.0, 2.2]
- polygon:
  - [1.6, 1.6]
  - [2.2, 1.6]
  - [2.2, 2.2]
  - [1.6, 2.2]
- polygon:
  - [2.2, 2.2]
  - [2.8, 2.2]
  - [2.8, 2.8]
  - [2.2, 2.8]
robot:
  start: [0.5, 0.5, 0.7854]
safety_radius: 0.22
goal: [3.5, 3.5]

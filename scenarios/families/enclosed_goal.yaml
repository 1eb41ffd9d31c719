name: enclosed_goal
description: 'the goal is inside a closed ring of four touching walls: no path (goal enclosed)'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.5, 1.5]
  - [2.7, 1.5]
  - [2.7, 1.7]
  - [1.5, 1.7]
- polygon:
  - [2.5, 1.7]
  - [2.7, 1.7]
  - [2.7, 2.7]
  - [2.5, 2.7]
- polygon:
  - [1.5, 2.5]
  - [2.5, 2.5]
  - [2.5, 2.7]
  - [1.5, 2.7]
- polygon:
  - [1.5, 1.7]
  - [1.7, 1.7]
  - [1.7, 2.5]
  - [1.5, 2.5]
robot:
  start: [0.5, 0.5, 0.7854]
safety_radius: 0.22
goal: [2.1, 2.1]
expect: {outcome: no_path}

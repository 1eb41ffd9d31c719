name: enclosed_by_gaps
description: 'the goal is in a ring whose four openings are all narrower than 2R: no path (gap too narrow)'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- polygon:
  - [1.5, 1.5]
  - [2.5, 1.5]
  - [2.5, 1.7]
  - [1.5, 1.7]
- polygon:
  - [2.7, 1.5]
  - [2.9, 1.5]
  - [2.9, 2.5]
  - [2.7, 2.5]
- polygon:
  - [1.9, 2.7]
  - [2.9, 2.7]
  - [2.9, 2.9]
  - [1.9, 2.9]
- polygon:
  - [1.5, 1.9]
  - [1.7, 1.9]
  - [1.7, 2.9]
  - [1.5, 2.9]
robot:
  start: [0.5, 0.5, 0.7854]
safety_radius: 0.22
goal: [2.2, 2.2]
expect: {outcome: no_path}

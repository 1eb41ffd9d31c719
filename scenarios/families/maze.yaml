name: maze
description: a serpentine maze of thin walls, corridors 0.9 m wide
units: m
bounds: [0, 0, 5, 5]
obstacles:
- polygon:
  - [1.0, 0.0]
  - [1.1, 0.0]
  - [1.1, 4.0]
  - [1.0, 4.0]
- polygon:
  - [2.0, 1.0]
  - [2.1, 1.0]
  - [2.1, 5.0]
  - [2.0, 5.0]
- polygon:
  - [3.0, 0.0]
  - [3.1, 0.0]
  - [3.1, 4.0]
  - [3.0, 4.0]
- polygon:
  - [4.0, 1.0]
  - [4.1, 1.0]
  - [4.1, 5.0]
  - [4.0, 5.0]
- polygon:
  - [1.1, 2.0]
  - [1.4, 2.0]
  - [1.4, 2.1]
  - [1.1, 2.1]
- polygon:
  - [3.7, 3.0]
  - [4.0, 3.0]
  - [4.0, 3.1]
  - [3.7, 3.1]
robot:
  start: [0.5, 0.5, 0.7854]
safety_radius: 0.22
goal: [4.5, 4.5]

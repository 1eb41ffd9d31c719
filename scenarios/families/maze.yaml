name: maze
description: 'a serpentine maze of thin walls: up, over, down and around'
units: m
bounds: [0, 0, 4, 3.5]
obstacles:
- polygon:
  - [1.3, 0.0]
  - [1.4, 0.0]
  - [1.4, 2.5]
  - [1.3, 2.5]
- polygon:
  - [2.6, 1.0]
  - [2.7, 1.0]
  - [2.7, 3.5]
  - [2.6, 3.5]
- polygon:
  - [1.4, 1.4]
  - [1.8, 1.4]
  - [1.8, 1.5]
  - [1.4, 1.5]
- polygon:
  - [3.3, 2.2]
  - [4.0, 2.2]
  - [4.0, 2.3]
  - [3.3, 2.3]
robot:
  start: [0.5, 0.5, 0.6947]
safety_radius: 0.22
goal: [3.5, 3.0]

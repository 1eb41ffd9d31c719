# Written by hand (scenarios/generate.py writes one-robot files only).
name: two_robots
description: 'two robots in one world: r1 along the bottom, r2 along the top, each around its own
  circle; a block in the middle keeps their turning-point paths apart (they never cross)'
units: m
bounds: [0, 0, 6, 4]
obstacles:
- circle: [3.0, 0.6, 0.25]
  name: bottom-post
- circle: [3.0, 3.4, 0.25]
  name: top-post
- polygon:
  - [2.0, 1.6]
  - [4.0, 1.6]
  - [4.0, 2.4]
  - [2.0, 2.4]
  name: middle-block
robots:
- name: r1
  start: [0.5, 0.6, 0.0]
  goal: [5.5, 0.6]
- name: r2
  start: [0.5, 3.4, 0.0]
  goal: [5.5, 3.4]
safety_radius: 0.22

# Written by hand: three straight paths through one point, each robot reaching it at about the
# same time; `coordination: priority` lets them through one after the other.
name: crossing
description: 'three robots whose straight paths cross at the centre at about the same time; with
  coordination: priority r2 waits for r1 and r3 for both (without it they collide)'
units: m
bounds: [0, 0, 4, 4]
obstacles:
- circle: [0.4, 3.6, 0.1]
  name: corner-post
robots:
- name: r1
  start: [0.5, 2.0, 0.0]
  goal: [3.5, 2.0]
- name: r2
  start: [2.0, 0.5, 1.5708]
  goal: [2.0, 3.5]
- name: r3
  start: [0.7, 0.7, 0.7854]
  goal: [3.3, 3.3]
safety_radius: 0.22
coordination: priority
expect:
  outcome: reached

# Written by hand: four lanes, walls between them, one robot per lane with its own start and goal.
name: four_lanes
description: 'a world split by three walls into four lanes, one robot per lane, each driving
  around the post in its own lane (two to the right, two to the left): no lane reaches another'
units: m
bounds: [0, 0, 6, 4.45]
obstacles:
- polygon: [[0.0, 1.0], [6.0, 1.0], [6.0, 1.15], [0.0, 1.15]]
  name: wall-1
- polygon: [[0.0, 2.15], [6.0, 2.15], [6.0, 2.3], [0.0, 2.3]]
  name: wall-2
- polygon: [[0.0, 3.3], [6.0, 3.3], [6.0, 3.45], [0.0, 3.45]]
  name: wall-3
- circle: [3.0, 0.65, 0.15]
  name: post-1
- circle: [2.6, 1.8, 0.15]
  name: post-2
- circle: [3.4, 2.95, 0.15]
  name: post-3
- circle: [3.0, 4.1, 0.15]
  name: post-4
robots:
- name: lane1
  start: [0.6, 0.5, 0.0]
  goal: [5.4, 0.5]
- name: lane2
  start: [5.4, 1.65, 3.14159]
  goal: [0.6, 1.65]
- name: lane3
  start: [0.8, 2.8, 0.0]
  goal: [5.0, 2.8]
- name: lane4
  start: [5.2, 3.95, 3.14159]
  goal: [1.0, 3.95]
safety_radius: 0.2
expect:
  outcome: reached
  max_cross_track: 0.1

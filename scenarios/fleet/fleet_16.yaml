name: fleet_16
description: 16 robots in one world, one lane each (every other one driving the other way), each around a post in
  its lane; the paths stay 0.74 m apart (th.plan per robot)
units: m
bounds: [0, 0, 4.0, 13.2]
obstacles:
- circle: [1.7, 0.72, 0.1]
  name: post-1
- circle: [2.0, 1.52, 0.1]
  name: post-2
- circle: [2.3, 2.32, 0.1]
  name: post-3
- circle: [1.7, 3.12, 0.1]
  name: post-4
- circle: [2.0, 3.92, 0.1]
  name: post-5
- circle: [2.3, 4.72, 0.1]
  name: post-6
- circle: [1.7, 5.52, 0.1]
  name: post-7
- circle: [2.0, 6.32, 0.1]
  name: post-8
- circle: [2.3, 7.12, 0.1]
  name: post-9
- circle: [1.7, 7.92, 0.1]
  name: post-10
- circle: [2.0, 8.72, 0.1]
  name: post-11
- circle: [2.3, 9.52, 0.1]
  name: post-12
- circle: [1.7, 10.32, 0.1]
  name: post-13
- circle: [2.0, 11.12, 0.1]
  name: post-14
- circle: [2.3, 11.92, 0.1]
  name: post-15
- circle: [1.7, 12.72, 0.1]
  name: post-16
robots:
- name: f01
  start: [0.5, 0.6, 0.0]
  goal: [3.5, 0.6]
- name: f02
  start: [3.5, 1.4, 3.1416]
  goal: [0.5, 1.4]
- name: f03
  start: [0.5, 2.2, 0.0]
  goal: [3.5, 2.2]
- name: f04
  start: [3.5, 3.0, 3.1416]
  goal: [0.5, 3.0]
- name: f05
  start: [0.5, 3.8, 0.0]
  goal: [3.5, 3.8]
- name: f06
  start: [3.5, 4.6, 3.1416]
  goal: [0.5, 4.6]
- name: f07
  start: [0.5, 5.4, 0.0]
  goal: [3.5, 5.4]
- name: f08
  start: [3.5, 6.2, 3.1416]
  goal: [0.5, 6.2]
- name: f09
  start: [0.5, 7.0, 0.0]
  goal: [3.5, 7.0]
- name: f10
  start: [3.5, 7.8, 3.1416]
  goal: [0.5, 7.8]
- name: f11
  start: [0.5, 8.6, 0.0]
  goal: [3.5, 8.6]
- name: f12
  start: [3.5, 9.4, 3.1416]
  goal: [0.5, 9.4]
- name: f13
  start: [0.5, 10.2, 0.0]
  goal: [3.5, 10.2]
- name: f14
  start: [3.5, 11.0, 3.1416]
  goal: [0.5, 11.0]
- name: f15
  start: [0.5, 11.8, 0.0]
  goal: [3.5, 11.8]
- name: f16
  start: [3.5, 12.6, 3.1416]
  goal: [0.5, 12.6]
safety_radius: 0.2
expect: {outcome: reached, max_cross_track: 0.1}

name: disturbed-fig9a-moderate
description: 'Fig. 9a world under the moderate disturbance profile (delay, loss, noise)'
units: cm
bounds: [0, 0, 500, 500]
obstacles:
- name: obstacle1
  polygon:
  - [115, 125]
  - [185, 125]
  - [185, 175]
  - [115, 175]
  height: 30
- name: obstacle2
  polygon:
  - [40, 222]
  - [93, 230]
  - [86, 280]
  - [46, 276]
  height: 30
- name: obstacle3
  polygon:
  - [305, 115]
  - [325, 115]
  - [325, 165]
  - [375, 165]
  - [375, 115]
  - [395, 115]
  - [395, 185]
  - [305, 185]
  height: 30
- name: obstacle4
  polygon:
  - [250, 210]
  - [290, 250]
  - [250, 290]
  - [210, 250]
  height: 30
- name: obstacle5
  polygon:
  - [285, 405]
  - [365, 405]
  - [365, 445]
  - [285, 445]
  height: 30
robot:
  start: [50, 50, 1.1071]
safety_radius: 22
goal: [150, 250]
disturbances:
  command_delay_ticks: 2
  command_delay_jitter_ticks: 1
  command_loss: 0.05
  odometry_loss: 0.02
  encoder_noise_rad: 0.002
  wheel_slip: 0.02
  lidar_noise_m: 0.01

name: gen-9191-005
description: >
  A procedural room (torch-garl worlds generate --seed 9191 --chamfer 0.21, room 5, attempt 9): corners of 98.3, 113.3, 106.3, 133.3, 88.7 deg; a curved wall (R = 1.1 m, 11 segments) bulging in; a doorway 1.9 m wide into an alcove 2.7 x 1.4 m; a square pillar (0.62 m) 1.7 m off a wall; a square pillar (0.58 m) 1.6 m off a wall.
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.000, 0.000]
      - [6.437, 0.000]
      - [7.240, 1.863]
      - [7.004, 2.027]
      - [6.821, 2.249]
      - [6.704, 2.513]
      - [6.664, 2.798]
      - [6.702, 3.083]
      - [6.816, 3.348]
      - [6.998, 3.571]
      - [7.233, 3.737]
      - [7.504, 3.834]
      - [7.792, 3.853]
      - [8.074, 3.793]
      - [8.792, 5.459]
      - [6.904, 7.022]
      - [3.812, 6.640]
      - [3.671, 6.750]
      - [3.667, 6.778]
      - [3.778, 6.919]
      - [4.037, 6.951]
      - [3.871, 8.291]
      - [1.177, 7.958]
      - [1.342, 6.618]
      - [1.604, 6.651]
      - [1.746, 6.541]
      - [1.749, 6.513]
      - [1.639, 6.371]
      - [-0.886, 6.059]
  - name: pillar 1
    closed: true
    solid: true
    points:
      - [2.911, 1.951]
      - [3.121, 1.741]
      - [3.316, 1.741]
      - [3.526, 1.951]
      - [3.526, 2.146]
      - [3.316, 2.356]
      - [3.121, 2.356]
      - [2.911, 2.146]
  - name: pillar 2
    closed: true
    solid: true
    points:
      - [1.292, 3.575]
      - [1.114, 3.337]
      - [1.137, 3.182]
      - [1.375, 3.004]
      - [1.530, 3.027]
      - [1.707, 3.265]
      - [1.685, 3.420]
      - [1.447, 3.597]
start_poses:  # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [3.218, 0.730, 0.0]
  - [0.279, 3.135, -81.7]
  - [7.383, 5.678, 140.4]

name: gen-9191-002
description: >
  A procedural room (torch-garl worlds generate --seed 9191 --chamfer 0.21, room 2, attempt 18): corners of 98.9, 61.3, 120.8, 79 deg; a doorway 2.1 m wide into an alcove 3.5 x 2.1 m; a notch 1.4 m wide standing 0.8 m into the room.
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.000, 0.000]
      - [3.453, 0.000]
      - [3.568, -0.115]
      - [3.568, -0.141]
      - [3.453, -0.256]
      - [3.163, -0.256]
      - [3.163, -2.400]
      - [6.680, -2.400]
      - [6.680, -0.256]
      - [5.830, -0.256]
      - [5.714, -0.141]
      - [5.714, -0.115]
      - [5.830, 0.000]
      - [9.062, 0.000]
      - [5.850, 5.877]
      - [3.596, 5.959]
      - [3.574, 5.376]
      - [3.357, 5.174]
      - [2.421, 5.208]
      - [2.218, 5.426]
      - [2.240, 6.009]
      - [-0.958, 6.126]
start_poses:  # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [6.815, 2.588, 118.7]
  - [0.242, 3.176, -81.1]

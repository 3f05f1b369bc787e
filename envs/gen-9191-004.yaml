name: gen-9191-004
description: >
  A procedural room (torch-garl worlds generate --seed 9191 --chamfer 0.21, room 4, attempt 2): corners of 110.7, 61.4, 101.2, 86.6 deg; a notch 1.9 m wide standing 0.9 m into the room; a notch 1.9 m wide standing 0.8 m into the room; a square pillar (0.44 m) 2.1 m off a wall; a square pillar (0.41 m) 1.5 m off a wall.
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.000, 0.000]
      - [2.933, 0.000]
      - [2.933, 0.646]
      - [3.143, 0.856]
      - [4.626, 0.856]
      - [4.836, 0.646]
      - [4.836, 0.000]
      - [8.071, 0.000]
      - [3.913, 7.641]
      - [2.190, 7.103]
      - [2.378, 6.503]
      - [2.240, 6.240]
      - [0.836, 5.801]
      - [0.573, 5.939]
      - [0.386, 6.539]
      - [-2.171, 5.740]
  - name: pillar 1
    closed: true
    solid: true
    points:
      - [4.080, 2.531]
      - [4.159, 2.798]
      - [4.138, 2.837]
      - [3.871, 2.916]
      - [3.833, 2.895]
      - [3.754, 2.628]
      - [3.775, 2.589]
      - [4.042, 2.510]
  - name: pillar 2
    closed: true
    solid: true
    points:
      - [0.393, 3.650]
      - [0.285, 3.410]
      - [0.299, 3.372]
      - [0.539, 3.264]
      - [0.577, 3.278]
      - [0.685, 3.518]
      - [0.670, 3.556]
      - [0.431, 3.664]
start_poses:  # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [5.351, 3.472, 118.6]
  - [-0.403, 3.128, -69.3]
  - [1.466, 0.730, 0.0]

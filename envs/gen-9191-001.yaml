name: gen-9191-001
description: >
  A procedural room (torch-garl worlds generate --seed 9191 --chamfer 0.21, room 1, attempt 2): corners of 101.4, 86.3, 99.5, 132, 120.8 deg; an alcove 2.2 m wide, 0.8 m deep; an alcove 2.2 m wide, 1.2 m deep; a round pillar (R = 0.44 m, 8 sides) 2.2 m off a wall.
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.000, 0.000]
      - [4.708, 0.000]
      - [4.918, -0.210]
      - [4.918, -0.773]
      - [7.069, -0.773]
      - [7.069, -0.210]
      - [7.279, 0.000]
      - [8.829, 0.000]
      - [8.343, 7.565]
      - [1.992, 8.211]
      - [-1.093, 5.414]
      - [-0.821, 4.065]
      - [-0.985, 3.817]
      - [-1.968, 3.619]
      - [-1.536, 1.479]
      - [-0.553, 1.678]
      - [-0.306, 1.514]
  - name: pillar 1
    closed: true
    solid: true
    points:
      - [6.372, 3.781]
      - [6.136, 4.017]
      - [5.803, 4.017]
      - [5.567, 3.781]
      - [5.567, 3.448]
      - [5.803, 3.212]
      - [6.136, 3.212]
      - [6.372, 3.448]
start_poses:  # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [7.857, 3.736, 93.7]
  - [5.093, 7.162, 174.2]
  - [2.459, 0.730, 0.0]
  - [0.940, 6.272, -137.8]

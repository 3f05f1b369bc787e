name: testing-sharp
description: >
  The testing world as it was until 2026-12-17, with sharp corners: for ideal-sonar tests only. It
  passes the proof with the ideal sonar (`torch-garl worlds check testing-sharp`) but not with the
  noisy one: the proof's controller fails 22-59 times per 10 min (noise seeds 0-4) at the 1.0 m
  recess, whose sharp jambs swallow the echoes (specular loss). The shipped `testing` world is this
  one with the corners that jut towards the robot chamfered (envs/README.md). Learning results
  reported before 2026-12-17 (docs/results.md) were tested here. A curved wall (a quarter circle
  of radius 3 m in 9 segments), an acute 53-degree wedge in the top wall (two convex corners around
  an acute concave one), a 1.0 m wide recess in the left wall, and two free-standing obstacles (a
  square pillar and a round one) near the walls.
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.0, 0.0]
      - [6.0, 0.0]
      - [6.521, 0.046]  # curved wall, centre (6, 3), radius 3
      - [7.026, 0.181]
      - [7.5, 0.402]
      - [7.928, 0.702]
      - [8.298, 1.072]
      - [8.598, 1.5]
      - [8.819, 1.974]
      - [8.954, 2.479]
      - [9.0, 3.0]
      - [9.0, 7.0]
      - [6.0, 7.0]
      - [5.0, 9.0]      # acute wedge, 53 degrees at its tip
      - [4.0, 7.0]
      - [0.0, 7.0]
      - [0.0, 4.4]      # recess in the left wall
      - [-0.6, 4.4]
      - [-0.6, 3.4]
      - [0.0, 3.4]
  - name: square pillar
    closed: true
    solid: true
    points: [[2.5, 1.4], [3.0, 1.4], [3.0, 1.9], [2.5, 1.9]]
  - name: round pillar
    closed: true
    solid: true
    points:
      - [7.277, 5.315]
      - [7.115, 5.477]
      - [6.885, 5.477]
      - [6.723, 5.315]
      - [6.723, 5.085]
      - [6.885, 4.923]
      - [7.115, 4.923]
      - [7.277, 5.085]
start_poses:
  - [2.0, 0.73, 0.0]
  - [8.27, 5.0, 90.0]
  - [2.0, 6.27, 180.0]
  - [0.73, 5.5, -90.0]

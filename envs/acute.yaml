name: acute
description: >
  A companion room to the training world for training runs that must take acute concave corners
  (ours, issue 30; not a world of the paper): a 10 m x 4.7 m pentagon whose concave corners are 65,
  55, 120, 150 and 150 degrees (the robot follows the wall on its right, counter-clockwise, so it
  meets the 55-degree corner at (10, 0) coming along the bottom wall and the 65-degree one at (0, 0)
  coming down the short left wall). The training world has only 90-degree concave corners; the
  world set [training, acute] was measured as a training set for GA + RL (docs/evidence.md, "Corners:
  the levers").
walls:
  - name: outer boundary
    closed: true
    points:
      - [0.0, 0.0]
      - [10.0, 0.0]
      - [6.712, 4.696]
      - [3.723, 4.435]
      - [1.266, 2.714]
start_poses:          # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [5.0, 0.73, 0.0]
  - [7.758, 1.929, 125.0]
  - [5.281, 3.838, -175.0]
  - [2.913, 2.977, -145.0]
  - [1.295, 1.048, -115.0]

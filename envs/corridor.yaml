name: corridor
description: >
  A small world for tests: a 2 m wide corridor running round a solid 4 m x 1 m block inside an
  8 m x 5 m rectangle. Following the outer wall on its right, the robot meets four concave corners
  per lap (about 480 steps).
walls:
  - name: outer wall
    closed: true
    points: [[0.0, 0.0], [8.0, 0.0], [8.0, 5.0], [0.0, 5.0]]
  - name: central block
    closed: true
    solid: true
    points: [[2.0, 2.0], [6.0, 2.0], [6.0, 3.0], [2.0, 3.0]]
start_poses:
  - [2.0, 0.73, 0.0]
  - [7.27, 2.5, 90.0]
  - [4.0, 4.27, 180.0]
  - [0.73, 2.5, -90.0]

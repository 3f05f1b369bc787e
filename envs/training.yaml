name: training
description: >
  The world where learning happens (protocol §1). A 10 m x 7 m room with an L-shaped notch and a 1 m
  thick partition rising 4.5 m from the bottom wall (a 2.5 m doorway between it and the top wall):
  three convex corners, where the wall turns away, each chamfered (the wall turns 90 degrees in two
  45-degree steps, 0.3 m apart); a shallow 0.8 m wide recess in the left wall (a gap in the wall the
  robot must pass, with two sharp convex corners); and six concave corners (a wall ahead). The robot
  follows the wall on its right, going counter-clockwise.
walls:
  - name: outer boundary with partition and recess
    closed: true
    points:
      - [0.0, 0.0]
      - [4.0, 0.0]
      - [4.0, 4.2]    # partition, west face
      - [4.3, 4.5]    # chamfered convex corner
      - [4.7, 4.5]    # partition, top
      - [5.0, 4.2]    # chamfered convex corner
      - [5.0, 0.0]    # partition, east face
      - [10.0, 0.0]
      - [10.0, 4.5]
      - [7.3, 4.5]    # notch: the wall turns away (chamfered) at (7, 4.5)
      - [7.0, 4.8]
      - [7.0, 7.0]
      - [0.0, 7.0]
      - [0.0, 4.4]    # recess in the left wall
      - [-0.5, 4.4]
      - [-0.5, 3.6]
      - [0.0, 3.6]
start_poses:          # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [2.0, 0.73, 0.0]
  - [9.27, 2.0, 90.0]
  - [5.0, 6.27, 180.0]
  - [0.73, 5.5, -90.0]
  - [5.73, 2.5, -90.0]
  - [3.27, 2.5, 90.0]

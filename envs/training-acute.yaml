name: training-acute
description: >
  The training world with two of its concave corners made acute (ours, issue 30; not a world of the
  paper): the right wall leans in from (12.5, 0), so the bottom-right corner is 61 degrees, and the
  left wall leans out from (0, 0) to (-3, 7), so the top-left corner is 67 degrees (the corners at
  its ends become 119 and 113). Everything else is the training world's: the partition with its
  chamfered top and the doorway above it, the chamfered notch, the 0.8 m recess (here in the leaning
  left wall), the other concave corners at 90 degrees. The robot follows the wall on its right,
  going counter-clockwise. The training world has only 90-degree concave corners, and policies
  learnt there fail at corners sharper than about 70 degrees (docs/results.md, "Corners").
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
      - [12.5, 0.0]   # 61-degree concave corner
      - [10.0, 4.5]
      - [7.3, 4.5]    # notch: the wall turns away (chamfered) at (7, 4.5)
      - [7.0, 4.8]
      - [7.0, 7.0]
      - [-3.0, 7.0]   # 67-degree concave corner
      - [-1.886, 4.4] # recess in the leaning left wall
      - [-2.345, 4.203]
      - [-2.03, 3.468]
      - [-1.571, 3.665]
start_poses:          # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right
  - [2.0, 0.73, 0.0]
  - [8.0, 0.73, 0.0]
  - [10.612, 1.895, 119.1]
  - [3.0, 6.27, 180.0]
  - [-0.115, 2.121, -66.8]
  - [5.73, 2.5, -90.0]
  - [3.27, 2.5, 90.0]

name: training-doorway
description: >
  The training world with a doorway in its top wall (ours, issue 30; not a world of the paper): a
  2.0 m doorway through a 0.3 m thick wall into an alcove 3.3 m x 1.75 m, drawn as `worlds generate`
  draws a doorway (the middle of its ranges: doorway 1.6-2.4 m, the alcove 0.3-1.0 m wider on each
  side, 1.3-2.2 m deep; the wall 0.15-0.3 m thick, the thickest, since with the noisy sonar the
  proof's controller fails in a doorway through a thinner wall: 0.7 failures per 10 min at 0.225 m,
  18.5 at 0.15 m) and chamfered as `--chamfer 0.21` chamfers it (each jamb's two corners cut back
  0.135 m, 0.45 of the wall's end). Everything else is the training world's. Following the wall on
  its right, counter-clockwise, the robot turns round the first jamb's end into the alcove, follows
  it round, and comes out turning 180 degrees round the second jamb's end. The training world's only
  wall end is its 1 m thick partition; policies learnt there fail most at the ends of thin walls, the
  jambs of generated rooms' doorways (docs/evidence.md, "Where the held-out failures sit").
walls:
  - name: outer boundary with partition, recess and doorway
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
      - [3.735, 7.000]   # doorway: the first jamb, the end of a 0.3 m wall, chamfered
      - [3.600, 7.135]
      - [3.600, 7.165]
      - [3.735, 7.300]
      - [4.250, 7.300]   # alcove
      - [4.250, 9.050]
      - [0.950, 9.050]
      - [0.950, 7.300]
      - [1.465, 7.300]   # the second jamb
      - [1.600, 7.165]
      - [1.600, 7.135]
      - [1.465, 7.000]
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

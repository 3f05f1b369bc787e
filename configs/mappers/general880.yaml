# The general mapper's inputs (distance and direction of the nearest echo on the right, distance ahead)
# on a 40 x 22 map: 880 states (ours).
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 40
layer2_cols: 22

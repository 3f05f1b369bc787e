# The general mapper's inputs on a 5 x 11 map: 55 states (ours).
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 5
layer2_cols: 11

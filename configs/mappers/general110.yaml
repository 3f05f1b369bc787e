# The general mapper's inputs on a 10 x 11 map: 110 states (ours): half the paper's state count.
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 10
layer2_cols: 11

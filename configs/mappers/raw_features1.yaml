# One layer (ours): a 20 x 11 map over the 9 clipped readings and the 3 derived inputs side by side.
layers: 1
features: [right_distance, right_direction, front_distance]

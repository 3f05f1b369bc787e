# The general mapper without the distance ahead: the nearest echo on the right alone (distance and
# direction, walls ahead counted 0.3 m nearer), one 20 x 11 map (ours).
layers: 1
features: [right_distance, right_direction]
front_sonars: []
right_sonars: []

# The paper's two layers with a third layer-1 map over the derived inputs (nearest echo on the right:
# distance and direction; distance ahead), layer 2 over the three winners: 220 states (ours).
features: [right_distance, right_direction, front_distance]

# The general mapper (ours, issue 22): one 20 x 11 Kohonen map (220 states, as the paper's) over what a
# right-wall follower steers by, derived from the sonar ring (torch_garl.perception.som.FEATURES): the distance and
# direction of the nearest echo of sonars 9 .. 15, 0 (walls ahead counted 0.3 m nearer, as the proof's
# controller counts them) and the distance ahead, min(sonar 15, 0, 1). No raw readings, no layer 1.
# Measured by `torch-garl som capacity` (docs/evidence.md, "State mappers"): its clone of the proof's
# controller fails about as often as the controller itself in held-out noisy-proved rooms.
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 20
layer2_cols: 11

# The paper's two layers, 880 states, sonar 9 (-157.5 deg) added to the right group (ours; sonars 9 and 3
# are unused by the paper's groups).
right_sonars: [9, 10, 11, 12, 13]
layer2_rows: 40
layer2_cols: 22

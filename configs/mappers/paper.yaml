# The paper's mapper (protocol §2): front and right sonar groups, one 8 x 8 map each, a 20 x 11 layer 2
# over their winners: 220 states (paper §5; the rest ours). The shipped default SOM is this config trained
# on the default data (torch-garl som build-default). Every key here is the built-in default.
front_sonars: [14, 15, 0, 1, 2]
right_sonars: [10, 11, 12, 13]
layers: 2
layer2_rows: 20
layer2_cols: 11

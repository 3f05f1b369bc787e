# The paper's two layers with 440 states (20 x 22 in layer 2; ours).
layer2_rows: 20
layer2_cols: 22

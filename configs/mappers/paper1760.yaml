# The paper's two layers with 1,760 states (40 x 44 in layer 2; ours).
layer2_rows: 40
layer2_cols: 44

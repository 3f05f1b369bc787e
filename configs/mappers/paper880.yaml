# The paper's two layers with 880 states (40 x 22 in layer 2; ours): finer states, same inputs.
layer2_rows: 40
layer2_cols: 22

# The paper's two layers, 880 states, readings clipped at 3.0 m instead of 2.0 m (ours).
clip_max: 3.0
layer2_rows: 40
layer2_cols: 22

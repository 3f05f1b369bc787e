# The two-layer Kohonen state mapper of protocol §2 (torch_garl.perception.som.SomConfig).
front_sonars: [14, 15, 0, 1, 2]   # -45 ... +45 deg
right_sonars: [10, 11, 12, 13]    # -135 ... -67.5 deg
clip_min: 0.15                    # m; readings are clipped to [clip_min, clip_max] and scaled to [0, 1]
clip_max: 2.0
layer1_rows: 8                    # one 8 x 8 map per group
layer1_cols: 8
layer2_rows: 20                   # 20 x 11 = 220 states
layer2_cols: 11
epochs: 10
batch_size: 256
lr_start: 0.5
lr_end: 0.01
sigma_start: 0.0                  # 0: half the grid's longer side
sigma_end: 0.3
seed: 0

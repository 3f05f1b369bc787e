# The general mapper (general.yaml) with a memory (ours, issue 22): its 220 Kohonen states times the last
# commanded turn (right, straight, left: torch_garl.perception.som.MEMORY), 660 states.
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 20
layer2_cols: 11
memory: turn

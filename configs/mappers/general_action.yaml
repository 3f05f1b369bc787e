# The general mapper (general.yaml) with a memory of the last action (ours, issue 22): its 220 Kohonen
# states times the nearest of the nine default actions to the last commanded turn
# (torch_garl.perception.som.MEMORY), 1,980 states.
layers: 1
features: [right_distance, right_direction, front_distance]
front_sonars: []
right_sonars: []
layer2_rows: 20
layer2_cols: 11
memory: action

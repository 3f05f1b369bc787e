# The paper's mapper with a memory (ours, issue 22): its 220 Kohonen states times the last commanded
# turn (right, straight, left: torch_garl.perception.som.MEMORY), 660 states. What the sonar alone cannot tell: whether
# the robot is turning into a corner or out of it.
front_sonars: [14, 15, 0, 1, 2]
right_sonars: [10, 11, 12, 13]
layers: 2
layer2_rows: 20
layer2_cols: 11
memory: turn

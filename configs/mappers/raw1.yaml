# One layer (ours): a 20 x 11 map over the 9 clipped front and right readings side by side, no layer 1.
layers: 1

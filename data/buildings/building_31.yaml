image: building_31.png
resolution: 0.05
origin:  [-26.00000, -11.0000, 0.]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196

# Paper Setting 1 (CVT): 100 m x 50 m at 0.25 m (400 x 200 cells).
x_min: -50.0
x_max: 50.0
y_min: -25.0
y_max: 25.0
resolution: 0.25

# Paper Setting 2 (Lift-Splat): 100 m x 100 m at 0.5 m (200 x 200 cells).
x_min: -50.0
x_max: 50.0
y_min: -50.0
y_max: 50.0
resolution: 0.5

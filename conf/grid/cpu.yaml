# Small grid for CPU runs: 50 m x 50 m around the car at 0.5 m (100 x 100 cells).
x_min: -25.0
x_max: 25.0
y_min: -25.0
y_max: 25.0
resolution: 0.5

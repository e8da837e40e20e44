# PETR-style 3-D points along each ray (supplementary): 3 * num_depths ch.
_target_: lara.embeddings.input.PetrEmbedding
num_depths: 16
depth_min: 1.0
depth_max: 60.0
position_range: [-60.0, 60.0, -60.0, 60.0, -10.0, 10.0]

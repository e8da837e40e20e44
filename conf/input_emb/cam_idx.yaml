# Input embedding: see lara.embeddings.input.CameraIndexEmbedding
_target_: lara.embeddings.input.CameraIndexEmbedding

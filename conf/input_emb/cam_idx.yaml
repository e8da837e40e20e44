# Input embedding: see lara.embeddings.input.CameraIndexEmbedding
_target_: lara.embeddings.input.CameraIndexEmbedding
init_std: ${learned_embedding_init_std}

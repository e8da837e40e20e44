# Input embedding: see lara.embeddings.input.RayEmbedding
_target_: lara.embeddings.input.RayEmbedding

# Input embedding: see lara.embeddings.input.PluckerEmbedding
_target_: lara.embeddings.input.PluckerEmbedding

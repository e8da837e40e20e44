# Input embedding: see lara.embeddings.input.CameraIndexEmbedding
_target_: lara.embeddings.input.CameraIndexEmbedding
init_std: ${oc.select:learned_embedding_init_std,1.0}  # train.yaml: learned_embedding_init_std

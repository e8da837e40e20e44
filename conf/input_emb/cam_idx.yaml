# Input embedding: see lara.embeddings.input.CameraIndexEmbedding
_target_: lara.embeddings.input.CameraIndexEmbedding
init_std: 1.0              # N(0, std) start (official code: torch.randn, std 1); 0.02 re-runs the older tables

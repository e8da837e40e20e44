# BEV query: X * Y x dim learned parameters (Table 2, CVT-style).
_target_: lara.embeddings.query.LearnedQuery
dim: 32
init_std: ${learned_embedding_init_std}

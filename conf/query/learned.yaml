# BEV query: X * Y x dim learned parameters (Table 2, CVT-style).
_target_: lara.embeddings.query.LearnedQuery
dim: 32
init_std: ${oc.select:learned_embedding_init_std,1.0}  # train.yaml: learned_embedding_init_std

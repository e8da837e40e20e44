# BEV query: X * Y x dim learned parameters (Table 2, CVT-style).
_target_: lara.embeddings.query.LearnedQuery
dim: 32

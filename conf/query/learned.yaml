# BEV query: X * Y x dim learned parameters (Table 2, CVT-style).
_target_: lara.embeddings.query.LearnedQuery
dim: 32
init_std: 1.0              # N(0, std) start (official code: torch.randn, std 1); 0.02 re-runs the older tables

# BEV query: normalised coordinates only (Table 2), 2 ch.
_target_: lara.embeddings.query.CoordsQuery

# BEV query: normalised coordinates + radial distance (paper eq. 3-4, the default), 3 ch.
_target_: lara.embeddings.query.CoordsRadialQuery

"""The shop layer around the geometry: the hob state kept between runs (:mod:`.hobstate`)."""

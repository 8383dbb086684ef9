"""Fields at fixed particle positions: the Voronoi remap, the field rates (flow), filters, the automatic step."""

"""Building the model from a scene: packing the wall, Delaunay bonds, Voronoi cells, masses and
rest geometry, all numpy / scipy, done once before a run."""

"""Scene: scenario files, meshes, candidate viewpoints and the geometry engine."""

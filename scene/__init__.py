"""Scene: scenario files, meshes, candidate viewpoints, the geometry engine, utilities, evaluation and
the scene server that answers the agents' queries."""

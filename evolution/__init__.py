"""evolution: MAP-Elites seeded with human designs, evaluation back-ends, campaigns and analysis."""

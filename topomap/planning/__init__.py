"""Planning on the topological map: heuristics, A* and the explorer's decisions."""

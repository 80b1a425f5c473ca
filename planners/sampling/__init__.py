"""Sampling-based planners: OMPL's RRT*, informed RRT*, RRT-Connect, BIT* and others behind one adapter."""

"""Trajectory and path optimisation: CasADi + Ipopt direct collocation (dynamic and static modes)."""

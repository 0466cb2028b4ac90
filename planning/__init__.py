"""Centralised planners over the feature tables: the exact coverage optimum (MILP), the exhaustive
thesis-objective optimum, and the greedy, random and selfish baselines the agents are compared with."""

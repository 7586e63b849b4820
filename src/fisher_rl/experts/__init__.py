"""Sim2sim experts: the artificial-potential-field planner and hand-written policies."""

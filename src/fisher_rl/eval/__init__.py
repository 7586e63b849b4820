"""Rollouts, indicator tables, plots and reports."""

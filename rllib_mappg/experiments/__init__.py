"""Multi-seed comparisons of MAPPG, MAPPO and MAPPG's ablations, and their reports."""

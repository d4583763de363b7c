"""Trajectory scaling under parameter uncertainty (paper sec. III-A, done right)."""

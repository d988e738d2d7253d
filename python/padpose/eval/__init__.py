"""Evaluation: suites of rendered frames with known truth, and the error metrics on them."""

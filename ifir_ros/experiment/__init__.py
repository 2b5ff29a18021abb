"""Experiments of the paper's Tables I and II: probe -> train -> evaluate -> report."""

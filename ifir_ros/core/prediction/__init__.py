"""Prediction: the closed-loop error a trained controller will reach, from the probe record alone.

- ``channel``: per-joint (or SISO) channel models fitted to the record and the loop at 1 kHz.
- ``arm_model``: the joint-space rigid arm identified from a Cartesian record's joint record.
"""

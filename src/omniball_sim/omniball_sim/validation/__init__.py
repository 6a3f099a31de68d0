"""Reproduction of the paper's numerical validation (§5) with the corrected model."""

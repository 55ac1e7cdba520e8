"""Simulated sequences on disk in the DSEC-like layout (DESIGN §3): one sequence or a split dataset."""

from ._dataset import DEFAULT_CHUNK_US, DatasetPlan, sequence_name, simulate_dataset, write_sequence

__all__ = ["DEFAULT_CHUNK_US", "DatasetPlan", "sequence_name", "simulate_dataset", "write_sequence"]

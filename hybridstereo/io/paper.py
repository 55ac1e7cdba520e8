"""The paper's dataset (Active-Event-Stereo real, RealSense-Event-Sim) and the one network padding."""

from ._paper import (
    NETWORK_SIZE,
    REAL,
    SIM,
    VARIANTS,
    PaperDataset,
    PaperVariant,
    pad_to_network,
    paper_depth_to_disparity,
    read_paper_disparity,
    read_paper_events,
    read_split_list,
    unpad,
    write_paper_sample,
)

__all__ = ["NETWORK_SIZE", "REAL", "SIM", "VARIANTS", "PaperDataset", "PaperVariant", "pad_to_network",
           "paper_depth_to_disparity", "read_paper_disparity", "read_paper_events", "read_split_list", "unpad",
           "write_paper_sample"]

"""Evaluation: run disparity methods over a dataset with one protocol and write tables."""

from ._datasets import PAPER_PERIOD_US, PaperSequence, find_sequences
from ._figures import FigureCollector
from ._methods import CLASSICAL_MAX_DISP, METHOD_NAMES, StreamMethod, make_method
from ._runner import (EvalSettings, Method, average_frames, evaluate_sequence, floor_frames, label_period_us,
                      run_evaluation)
from ._tables import CSV_COLUMNS, SCENARIO_KEYS, markdown_report, write_reports

__all__ = ["CLASSICAL_MAX_DISP", "FigureCollector", "PAPER_PERIOD_US", "PaperSequence", "CSV_COLUMNS", "METHOD_NAMES", "StreamMethod", "make_method", "SCENARIO_KEYS", "EvalSettings", "Method", "average_frames", "evaluate_sequence",
           "find_sequences", "floor_frames", "label_period_us", "markdown_report", "run_evaluation", "write_reports"]

"""Recordings and in-process runs as pandas DataFrames, and the metrics of a run.

``load(path)`` gives one row per sample index, indexed by sim time in s (``t_s``), with the
columns :mod:`lab.analysis.frames` describes; :func:`frame_from_sim` builds the same frame
from a SimResult through the same code (:func:`frame`), so reports and comparisons have one
path. The modules: :mod:`~lab.analysis.frames` (the frame), :mod:`~lab.analysis.reading`
(recordings), :mod:`~lab.analysis.tracking` (metrics), :mod:`~lab.analysis.steps` (step
responses), :mod:`~lab.analysis.describe` (``lab info``), :mod:`~lab.analysis.defaults`
(what a run that does not say falls back to); figures and pages in
:mod:`~lab.analysis.report` and :mod:`~lab.analysis.compare`.
"""

from lab.analysis.defaults import default_links, default_sample_time
from lab.analysis.describe import info, load_with_info
from lab.analysis.frames import FRAME_TOPICS, frame, frame_from_sim, sim_tables
from lab.analysis.reading import load, load_topics
from lab.analysis.steps import SETTLING_BAND, STEP_COLUMNS, is_stepwise, step_metrics
from lab.analysis.tracking import AnalysisError, metrics, sample_time
from lab.recording.arrays import Payloads, scan_file

__all__ = [
    "FRAME_TOPICS",
    "SETTLING_BAND",
    "STEP_COLUMNS",
    "AnalysisError",
    "Payloads",
    "default_links",
    "default_sample_time",
    "frame",
    "frame_from_sim",
    "info",
    "is_stepwise",
    "load",
    "load_topics",
    "load_with_info",
    "metrics",
    "sample_time",
    "scan_file",
    "sim_tables",
    "step_metrics",
]

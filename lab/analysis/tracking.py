"""Tracking metrics of a frame, per joint, as ``lab sim`` and ``lab up`` print them."""

from __future__ import annotations

import numpy as np
import pandas as pd

from lab.analysis.defaults import default_sample_time
from lab.core import JOINTS
from lab.core.metrics import tracking
from lab.errors import LabError

__all__ = ["AnalysisError", "metrics", "sample_time"]


class AnalysisError(LabError, ValueError):
    """A frame lacks what an analysis needs (columns, samples)."""


def _errors(df: pd.DataFrame) -> np.ndarray:
    """(n, 2) boom and arm errors in deg, rows where either is NaN left out."""
    cols = [f"{j}_err_deg" for j in JOINTS]
    missing = [c for c in cols if c not in df]
    if missing:
        raise AnalysisError(
            f"no {', '.join(missing)}: the frame needs rig/state and trajectory/reference"
        )
    err = df[cols].to_numpy()
    err = err[~np.isnan(err).any(axis=1)]
    if not len(err):
        raise AnalysisError("no sample has both a reference and an encoder angle")
    return err


def sample_time(df: pd.DataFrame) -> float:
    """T in s: ``df.attrs["sample_time_s"]``, else the median step of the time index, else
    the default configuration's."""
    dt = df.attrs.get("sample_time_s")
    if dt:
        return float(dt)
    if len(df) < 2:
        return default_sample_time()
    return float(np.median(np.diff(df.index.to_numpy(np.float64))))


def metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Tracking metrics per joint (rows boom, arm), as ``lab sim`` and ``lab up`` print them:
    max_abs_error_deg, rms_error_deg, iae_deg_s (sum |e| T) and p2p_error_deg, from
    lab.core.metrics.tracking over the rows that have both a reference and an encoder angle.
    """
    result = tracking(_errors(df), sample_time(df))
    return pd.DataFrame([result[j].as_dict() for j in JOINTS], pd.Index(JOINTS, name="joint"))

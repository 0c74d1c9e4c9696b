"""lab: a zenoh-distributed control laboratory for the MMP mini excavator."""

__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    """``lab.load`` and ``lab.metrics``: the analysis entry points, imported on first use."""
    if name in ("load", "load_topics", "metrics"):
        from lab import analysis

        return getattr(analysis, name)
    raise AttributeError(f"module 'lab' has no attribute {name!r}")

"""lab: a zenoh-distributed control laboratory for the MMP mini excavator."""

__version__ = "0.1.0"

__all__ = ["load", "load_topics", "metrics"]
"""The analysis entry points (:mod:`lab.analysis`), imported on first use: ``import lab``
loads no pandas."""


def __getattr__(name: str) -> object:
    """``lab.load``, ``lab.load_topics`` and ``lab.metrics``, from :mod:`lab.analysis`."""
    if name in __all__:
        from lab import analysis

        return getattr(analysis, name)
    raise AttributeError(f"module 'lab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

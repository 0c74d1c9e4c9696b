"""What a run that does not say falls back to: the default configuration's values.

``lab/configs/default.toml`` is the one source of them; it is read on first use (importing
:mod:`lab.config` only then) and once per process.
"""

from __future__ import annotations

from functools import cache

__all__ = ["default_links", "default_sample_time"]


@cache
def default_links() -> tuple[float, float]:
    """(l1, l2): the default rig's boom and arm lengths in m (``[rig.links]``)."""
    from lab import config
    from lab.core.rig import RigParams

    links = config.load_section("rig", RigParams).links
    return links.boom_length_m, links.arm_length_m


@cache
def default_sample_time() -> float:
    """T in s: the default ``[run] sample_time_s``."""
    from lab import config

    return config.load_section("run", config.RunConfig).sample_time_s

"""lab: a zenoh-distributed control laboratory for the MMP mini excavator.

``lab.Controller``, ``lab.KernelController``, ``lab.Parameter``, ``lab.Term`` and
``lab.kernel`` are the controller API (:mod:`lab.core.control`); ``lab.Plant`` and
``lab.PlantFault`` the plant API (:mod:`lab.core.plant`); ``lab.load``,
``lab.load_topics`` and ``lab.metrics`` read recordings (:mod:`lab.analysis`); ``lab.sim``
and ``lab.compare`` run the loop in process for notebooks (:mod:`lab.api`);
``lab.load_campaign`` reads a campaign's table (:mod:`lab.campaign.table`). Each is imported
on first use: ``import lab`` loads neither numba nor pandas.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

_CONTROL = ("Controller", "KernelController", "Parameter", "Term", "kernel")
_PLANT = ("Plant", "PlantFault")
_ANALYSIS = ("load", "load_topics", "metrics")
_CAMPAIGN = ("load_campaign",)
_API = ("compare", "sim")
__all__ = ["Controller", "KernelController", "Parameter", "Term", "kernel"]
__all__ += ["Plant", "PlantFault"]
__all__ += ["load", "load_topics", "metrics"]
__all__ += ["compare", "sim"]
__all__ += ["load_campaign"]

if TYPE_CHECKING:
    from lab.analysis import load, load_topics, metrics
    from lab.api import compare, sim
    from lab.campaign.table import load as load_campaign
    from lab.core.control import Controller, KernelController, Parameter, Term, kernel
    from lab.core.plant import Plant, PlantFault


def __getattr__(name: str) -> object:
    """The names of ``__all__``, from the module that defines them."""
    if name in _CONTROL:
        from lab.core import control

        return getattr(control, name)
    if name in _PLANT:
        from lab.core import plant

        return getattr(plant, name)
    if name in _ANALYSIS:
        from lab import analysis

        return getattr(analysis, name)
    if name in _CAMPAIGN:
        from lab.campaign import table

        return table.load
    if name in _API:
        from lab import api

        return getattr(api, name)
    raise AttributeError(f"module 'lab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

"""cvip-sim: a MuJoCo testbed for the CVIP 2 active vibration isolator on a shaker table.

The package is layered; each layer imports only the layers below it:

==================  ===================================================================
``cvip_sim.cli``    the ``cvip-sim`` command line, its subcommands and the demo
``cvip_sim.viz``    rerun recordings, campaign recordings, static figures
``cvip_sim.control`` controller synthesis (thesis chapter 3), closed-loop runs, metrics
``cvip_sim.experiments`` roving campaigns, excitation, the cold-plate reference process
``cvip_sim.sim``    parameters, the MJCF model, signal chain, plant, linearisation, modes
``ident``           identification (numpy/scipy only; never imports this package)
==================  ===================================================================

``envs`` (Gymnasium environments) sits on top of all of it. The names below are the
short entry points; each is loaded on first use, so ``import cvip_sim`` stays cheap and
the command line can still set the BLAS thread count before numpy is imported.

Examples
--------
>>> from cvip_sim import Plant, linearize
>>> plant = Plant(table="tightened")
>>> G = linearize(plant)
>>> G.dt
0.001
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from cvip_sim._version import __version__

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    "PlatformParams": "cvip_sim.sim.params",
    "SignalChainConfig": "cvip_sim.sim.signal_chain",
    "build_model": "cvip_sim.sim.model",
    "modes": "cvip_sim.sim.modes",
    "Plant": "cvip_sim.sim.plant",
    "PlantBatch": "cvip_sim.sim.batch",
    "linearize": "cvip_sim.sim.linearize",
    "CampaignSpec": "cvip_sim.experiments.spec",
    "run_campaign": "cvip_sim.experiments.campaign",
    "run_closed_loop": "cvip_sim.control.closed_loop",
    "run_open_loop": "cvip_sim.control.closed_loop",
    "design_controller": "cvip_sim.control.design",
    "Recorder": "cvip_sim.viz.recorder",
}

__all__ = [
    "CampaignSpec",
    "Plant",
    "PlantBatch",
    "PlatformParams",
    "Recorder",
    "SignalChainConfig",
    "__version__",
    "build_model",
    "design_controller",
    "linearize",
    "modes",
    "run_campaign",
    "run_closed_loop",
    "run_open_loop",
]

if TYPE_CHECKING:
    from cvip_sim.control.closed_loop import run_closed_loop, run_open_loop
    from cvip_sim.control.design import design_controller
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.experiments.spec import CampaignSpec
    from cvip_sim.sim.batch import PlantBatch
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.model import build_model
    from cvip_sim.sim.modes import modes
    from cvip_sim.sim.params import PlatformParams
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig
    from cvip_sim.viz.recorder import Recorder


def __getattr__(name: str) -> Any:
    # PEP 562: load the defining module on first access only.
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'cvip_sim' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})

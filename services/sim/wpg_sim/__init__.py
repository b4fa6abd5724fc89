"""wpg_sim: the simulated robot of hybrid-wpg (MuJoCo physics of the robot config's URDF).

- :mod:`wpg_sim.config`: settings (robot config ``[servo]``, ``config/sim.toml``, scenario
  ``sim`` and ``[[disturbance]]``), validated; :class:`~wpg_sim.config.ConfigError`.
- :mod:`wpg_sim.physics`: :class:`~wpg_sim.physics.Simulator` and
  :class:`~wpg_sim.physics.MeasuredState`.
- :mod:`wpg_sim.playback`: open-loop playback of ``joints.csv`` (``python -m wpg_sim play``).
- :mod:`wpg_sim.render`: GIF of a playback (``python -m wpg_sim render``).

Importing the package does not import MuJoCo (the renderer's GL backend must be chosen first),
so the submodules are loaded on first use.
"""

from importlib import import_module
from typing import Any

__all__ = ["ConfigError", "MeasuredState", "SimConfig", "Simulator", "load", "load_scenario"]

_WHERE = {"ConfigError": "config", "SimConfig": "config", "load": "config",
          "load_scenario": "config", "MeasuredState": "physics", "Simulator": "physics"}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

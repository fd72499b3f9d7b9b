"""The measured or given ranges the numeric plan sizes its signals by, and where each came from.

A signal with no declared range (:mod:`codegen.lower`) takes the format of
its largest |value| times the headroom. That value is, per signal (keys
``c<c>_<name>`` of :class:`codegen.profile.Profile`):

* ``config``: the channel's ``[channel.ranges]``, ``max(|low|, |high|)`` of
  the signal's ``[low, high]``, over any measured value;
* ``log``: with a log (``--profile-from LOG.csv``), the log's measurements
  through the float controller, open loop (:func:`codegen.profile.profile_log`);
  the plant, if any, is not run;
* ``profiled``: without a log, the closed loop against the config's plant
  (:func:`codegen.profile.profile`).

Without a plant and a log, the config's ranges are all there is;
:func:`codegen.lower.build_plan` refuses a plan that lacks one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from .config import Config
from .logs import read_log
from .profile import profile, profile_log
from .simulate import build_scenario


@dataclass(frozen=True)
class SignalRanges:
    """Max |value| of signals of the step and the origin of each ("config", "log", "profiled")."""
    values: Mapping[str, float]
    origins: Mapping[str, str]
    log: str | None = None        # the log the "log" values come from

    @classmethod
    def measured(cls, values: Mapping[str, float], origin: str, log: str | None = None) -> "SignalRanges":
        return cls(MappingProxyType(dict(values)), MappingProxyType({name: origin for name in values}), log)

    def with_config(self, config: Config) -> "SignalRanges":
        """These ranges with the config's ``[channel.ranges]`` over them."""
        values, origins = dict(self.values), dict(self.origins)
        for c, ch in enumerate(config.channels):
            for name, (low, high) in ch.ranges.items():
                values[f"c{c}_{name}"] = max(abs(low), abs(high))
                origins[f"c{c}_{name}"] = "config"
        return SignalRanges(MappingProxyType(values), MappingProxyType(origins), self.log)


def signal_ranges(config: Config, controller, profile_from: str | Path | None = None,
                  progress: bool = False) -> SignalRanges:
    """The plan's ranges: the log ``profile_from`` replayed through ``controller``, else the closed loop
    against the plant, else none; the config's ``[channel.ranges]`` over them."""
    if profile_from is not None:
        measured = SignalRanges.measured(profile_log(controller, read_log(profile_from, config), progress),
                                         "log", str(profile_from))
        return measured.with_config(config)
    if config.plant is not None:
        return closed_loop_ranges(build_scenario(config), progress)
    return SignalRanges.measured({}, "").with_config(config)           # the config's ranges alone


def closed_loop_ranges(scenario, progress: bool = False) -> SignalRanges:
    """The ranges of the closed loop of ``scenario`` against its plant (cached), the config's over them."""
    return SignalRanges.measured(profile(scenario, progress), "profiled").with_config(scenario.config)

"""One root exception and one subclass per layer.

The CLI turns any :class:`WsrnError` into one clear line on stderr and exit status 1 (2 for a
:class:`ConfigError`: the command line or its config is wrong); anything else is a bug and keeps
its traceback.
"""

from __future__ import annotations

__all__ = [
    "WsrnError",
    "ConfigError",
    "ScenarioError",
    "RadioError",
    "DecodeError",
    "PcapError",
    "ProtocolError",
    "DataFileError",
    "PlanningError",
    "PathError",
]


class WsrnError(Exception):
    """Root of every error wsrn raises on purpose."""


class ConfigError(WsrnError, ValueError):
    """A configuration value (TOML file, CLI argument, dataclass field) is invalid.

    The message names the offending field by its dotted path, e.g.
    ``protocol.duty_cycle: must be in (0, 1], got 1.5``.
    """


class ScenarioError(ConfigError):
    """A scenario is inconsistent (object outside the room, duplicate MAC, ...)."""


class RadioError(WsrnError):
    """Misuse of the radio layer (unknown channel, frame too long, ...)."""


class DecodeError(RadioError, ValueError):
    """Bytes that are not a valid frame or message; the message says what is wrong."""


class PcapError(DecodeError):
    """A pcap file that cannot be read."""


class ProtocolError(WsrnError):
    """A protocol rule that cannot be honoured with the given parameters."""


class DataFileError(WsrnError, ValueError):
    """A data file (CSV, log) is malformed: the message names file, line and column."""


class PlanningError(WsrnError):
    """No path on the floor plan: the goal is not on free floor, or it cannot be reached."""


class PathError(WsrnError):
    """An input that is missing or unreadable, or an output that exists or cannot be written.

    The message starts with the path: ``runs/x: exists; pass --force to replace it``.
    """

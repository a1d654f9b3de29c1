"""Typed errors the CLI turns into one-line messages and exit codes.

Exit codes: 2 for bad input or refused output (the user must change something), 3 for a
well-formed request with no answer (an unreachable goal), 130 for an interruption.
"""

from __future__ import annotations


class LuojiaError(Exception):
    """Base of every error the library raises on purpose."""

    exit_code = 2


class InputError(LuojiaError):
    """An input file or argument is missing, malformed or unsupported."""


class ConfigError(InputError):
    """A configuration value (a TOML key, a planner limit) is unknown, mistyped or out of range."""


class RecordingError(InputError):
    """A recording could not be read (unknown container, corrupt data, no usable topic)."""


class OutputError(LuojiaError):
    """An output would overwrite data without --force, or the folder is in use."""


class PlanningError(LuojiaError):
    """The query was valid but has no solution (start/goal occupied, outside, unreachable)."""

    exit_code = 3


class Interrupted(LuojiaError):
    """Work stopped on SIGINT/SIGTERM after saving what was done."""

    exit_code = 130

"""Domain exceptions of the diagnostics core, in one place.

Each one also derives from the built-in exception a caller would expect (``ValueError`` for bad
arguments or data, ``RuntimeError`` for numerical trouble), so ``except ValueError`` keeps working.
A node catches :class:`DiagnosticsError`, counts the rejection and carries on.
"""

from __future__ import annotations


class DiagnosticsError(Exception):
    """Base of every exception raised on purpose by :mod:`diagnostics`."""


class ParameterError(DiagnosticsError, ValueError):
    """A parameter outside its allowed range; the message names the parameter and the range."""


class GeometryError(ParameterError):
    """A baseline (or state) of another gear geometry than the monitor's: one line saying what differs."""


class ObservationError(DiagnosticsError, ValueError):
    """An observation a chart cannot take (NaN or infinite)."""


class StateError(DiagnosticsError, ValueError):
    """A saved state that does not describe this object (wrong chart, missing or bad fields)."""


class InsufficientDataError(DiagnosticsError, ValueError):
    """Too few (or degenerate) data for an estimate, e.g. a Phase I baseline with zero spread."""


class ConvergenceError(DiagnosticsError, RuntimeError):
    """A numerical method that did not reach its answer (e.g. a root that is not bracketed)."""

"""Error classes of the discrepancy workflow; each message is one sentence naming the problem.

A model file or effect the workflow cannot use raises the wheel library's own errors
(`rover_hil.wheel.errors`); these are about the measurements and the workflow's settings.
"""

from __future__ import annotations


class DiscrepancyError(ValueError):
    """Input the workflow cannot use: bad data, bad settings."""


class DataError(DiscrepancyError):
    """A measurement file, column mapping or row filter that cannot be used."""

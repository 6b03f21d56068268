"""Errors a command reports in one line instead of a traceback."""

from __future__ import annotations


class OperatorError(Exception):
    """A failure the person at the robot acts on from its message alone: a device that stopped
    answering, a driver's missing SDK, a demonstration that ended without success. By the time
    one reaches the command line the robot has been stopped and nothing on disk is half written,
    so ``autoserl`` prints the message and exits 1. Bad input is a ``ValueError`` (exit 2)."""

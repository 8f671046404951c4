"""Voltage controllers for armsim: PID, open-loop voltage, and the neural controller (ann)."""

from controllers.base import Controller
from controllers.pid import PID, STUDY_GAINS
from controllers.voltage import OpenLoopVoltage

__all__ = ["Controller", "PID", "STUDY_GAINS", "OpenLoopVoltage"]

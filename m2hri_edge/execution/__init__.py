"""Execution E_i: runs an accepted policy, one action after another."""

from m2hri_edge.execution.base import Executor, RecordingExecutor

__all__ = ["Executor", "RecordingExecutor"]

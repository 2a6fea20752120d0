"""Coordination: who answers each user turn (rules, calibrated scores, fail-closed), or each agent alone."""

from m2hri_edge.coordination.addressing import find_addressing
from m2hri_edge.coordination.coordinator import Candidate, Coordinator, LocalDecider
from m2hri_edge.coordination.scoring import FEATURES, ScoreModel

__all__ = ["FEATURES", "Candidate", "Coordinator", "LocalDecider", "ScoreModel", "find_addressing"]

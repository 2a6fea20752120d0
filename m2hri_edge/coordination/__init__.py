"""Coordination: who answers each user turn (rules, calibrated scores, fail-closed), or each agent alone."""

from m2hri_edge.coordination.addressing import find_addressing
from m2hri_edge.coordination.base import Candidate, Decider
from m2hri_edge.coordination.coordinator import Coordinator, LocalDecider
from m2hri_edge.coordination.scoring import FEATURES, ScoreModel

__all__ = ["FEATURES", "Candidate", "Coordinator", "Decider", "LocalDecider", "ScoreModel", "find_addressing"]

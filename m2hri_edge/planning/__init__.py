"""Planning R_i: the action library Gamma and the LLM planner that emits ordered action lists."""

from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.planning.planner import Planner, PlanRequest
from m2hri_edge.planning.prompt import system_prompt

__all__ = ["ActionLibrary", "PlanRequest", "Planner", "system_prompt"]

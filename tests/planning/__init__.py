"""Tests of m2hri_edge/planning/: action library, planner, requests, streaming, memory use, guidance."""

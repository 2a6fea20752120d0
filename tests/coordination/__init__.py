"""Tests of m2hri_edge/coordination/: the coordinator, its features, outcomes and addressee model."""

"""Perception: speech (faster-whisper), camera cues (OpenCV), an optional VLM, fused per agent.

``Perception(cfg).observe(...)`` gives each agent its own :class:`~m2hri_edge.types.Observation`.
Importing this package needs only numpy; models are loaded on first use.
"""

from m2hri_edge.perception.fusion import INTERRUPTED_NOTE, Perception

__all__ = ["INTERRUPTED_NOTE", "Perception"]

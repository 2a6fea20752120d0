"""Robot adapters: the NAOqi one (``qi_adapter``), the twin (``twin_adapter``), a recording fake."""

from nao_client.adapters.base import AdapterError, Frame, RobotAdapter, RobotEvent

__all__ = ["AdapterError", "Frame", "RobotAdapter", "RobotEvent"]

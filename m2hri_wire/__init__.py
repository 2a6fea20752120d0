"""The contract both ends of the bridge share: the controller (m2hri_edge.bridge) and nao_client.

``protocol`` (the message envelope, its schema and limits), ``keys`` and ``trust`` (CurveZMQ key files,
the allow-list, the twin's approval key, safe loading), ``security`` (CURVE or loopback-only plain
sockets) and ``settings`` (the config sections both ends read: ``[bridge]``, ``[twin]``, the robots of
``[[agents]]``). It imports neither end, only pyzmq, jsonschema and the standard library, so nao_client
runs beside the robots without the controller's package; nothing is imported by this ``__init__``.
"""

"""The controller's end of the authenticated ZMQ bridge to nao_client.

``client`` (the DEALER end), ``executor`` (BridgeExecutor, the Executor for real robots), ``local``
(twin-only mode: nao_client as a local subprocess), ``testing`` (loopback lab configs for tests and
the benchmark in :mod:`m2hri_edge.evaluation.bridge`), ``cli``. The wire contract it shares with
nao_client (protocol, keys, security, settings) is the top-level :mod:`m2hri_wire`; nothing here
imports nao_client.
"""

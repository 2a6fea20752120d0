"""The authenticated ZMQ bridge between the controller and nao_client.

``protocol`` (the envelope, its schema and limits), ``keys`` and ``security`` (CurveZMQ key files,
the allow-list, the twin's approval key), ``client`` (the DEALER end), ``executor`` (BridgeExecutor,
the Executor for real robots), ``local`` (twin-only mode: nao_client as a local subprocess), ``cli``.
Everything here needs only pyzmq, jsonschema and the standard library, so nao_client shares it
without the LLM stack; nothing is imported by this ``__init__``.
"""

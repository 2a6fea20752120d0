"""The PyBullet digital twin of the two NAO robots: model, behaviours as data, validator, mirror, renderer.

Importable without m2hri_edge, the LLM stack or torch (nao_client uses the validator and approvals too).
PyBullet is imported only by :mod:`twin.world` and the modules that render.

Modules, in the order an action meets them:
    library    gestures and postures from ``twin/data/*.toml``
    limits     joint, head-coupling, velocity, balance and locomotion limits; the planner's ACTION_BOUNDS
    contacts   where the soles and the seat touch the floor (pure geometry)
    validator  validate(action, state, limits, world) -> Verdict
    approval   approve / verify: an HMAC bound to the exact validated action
    world      the room, robots and user in one PyBullet DIRECT client; world_from_settings builds one
    mirror     replays executed actions so the twin tracks the robots
    render     scene stills and head-camera frames
    replay     a session transcript replayed as frames or a video
"""

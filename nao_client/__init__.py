"""nao_client: runs beside the NAO robots and executes only twin-approved actions.

It receives commands over the authenticated bridge (:mod:`nao_client.server`), checks each action's
approval and re-validates it with the twin's validator (:mod:`nao_client.guard`), and drives the
robots through an adapter (:mod:`nao_client.adapters`: NAOqi, the PyBullet twin, or a recording
fake). It imports nothing of m2hri_edge: the wire contract and the config sections it reads are in
:mod:`m2hri_wire`, its twin comes from :mod:`twin` alone.
"""

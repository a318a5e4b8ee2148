"""A monitor group: monitors that share the gearboxes of their pattern and fail over by themselves.

The pure parts live here (no Zenoh): :mod:`services.group.rendezvous` decides who owns a gearbox,
:mod:`services.group.handover` keeps what a standby needs to take a gearbox over and plans the
takeover. The Zenoh side (liveliness, replicas, the hooks into the monitor node) is
:mod:`services.nodes.monitor_group`. docs/streaming.md, "A monitor group", says what it guarantees.
"""

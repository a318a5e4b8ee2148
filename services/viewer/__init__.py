"""The viewer: gearmon's messages shown in Rerun, live or from a recording.

inbox (the hand-over from Zenoh's threads), state (per gearbox), rerun_view (messages -> Rerun log
calls), markdown (the text panels), entities and layout (entity paths, blueprint, colours), envelope
(the raw trace's min/max), sinks (viewer processes, ports, .rrd files), offline (an MCAP file).
No Zenoh here: the live node is services.nodes.view.
"""

"""The monitor's per-gearbox streaming core, with no Zenoh: what the monitor node and `gearmon
analyze` share (payloads in, the messages to publish out). The node shell (services/nodes/monitor.py)
only moves bytes between Zenoh and it; analyze feeds it a file's payloads."""

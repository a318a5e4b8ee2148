"""The node shells: one module per gearmon process, Zenoh I/O around a pure core."""

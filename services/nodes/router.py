"""Run a Zenoh router in-process (zenoh's router mode), multicast scouting off by default.

Other nodes connect to it as clients (`--connect tcp/HOST:7447`). Routers chain with `--connect`
to another router's endpoint: that is how gearmon scales across machines (see docs/streaming.md).
Stops cleanly on Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import json
import sys
import threading

from services.settings import RouterConfig, load
from services.settings.node import add_router_arguments
from services.nodes.session import open_session, stop_event_on_signals


def configure(parser) -> None:
    add_router_arguments(parser)


def main(config: RouterConfig, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    session_config = config.zenoh()
    with open_session(session_config) as session:
        print(
            f"gearmon router {session.zid()} listening on "
            + " ".join(json.loads(session_config.get_json("listen/endpoints")))
            + (f", chained to {' '.join(config.connect)}" if config.connect else ""),
            file=sys.stderr, flush=True,
        )
        stop.wait()
    return 0


def run(args) -> int:
    config = load(RouterConfig, args, "router")
    return main(config, stop_event_on_signals())

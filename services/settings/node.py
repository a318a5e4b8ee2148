"""What every node shares (how it reaches Zenoh, its log level) and the settings of the nodes that
need little more: the router, the alarm printer, the replay of a recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.settings.fields import DEFAULT_CONNECT, Fallback, GearboxPattern, LogLevel, Speed
from services.settings.flags import add_config_argument, add_session_arguments, default_help


class NodeConfig(BaseModel):
    """What every node shares: how it reaches Zenoh."""

    model_config = ConfigDict(extra="forbid")

    log_level: LogLevel = Field("info", description="least severe stderr lines shown (services/logs.py)")
    # None: the endpoints of the --zenoh-config file, or DEFAULT_CONNECT without a file.
    connect: Annotated[list[str] | None, Fallback(DEFAULT_CONNECT)] = Field(None, description="router endpoints")
    listen: list[str] | None = None
    zenoh_config: Path | None = None

    @model_validator(mode="after")
    def _zenoh_config_loads(self):
        # Build the zenoh config once here so a bad file or endpoint is a settings error, not a crash.
        self.zenoh()
        return self

    def zenoh(self):
        """Clients of a router; a node that listens runs as a peer so others can connect to it."""
        connect = self.connect
        if connect is None and self.zenoh_config is None:
            connect = [DEFAULT_CONNECT]
        return _zenoh_config(
            mode="peer" if self.listen else "client", connect=connect or (), listen=self.listen or (),
            zenoh_config_file=self.zenoh_config,
        )


def _zenoh_config(**kwargs):
    # Only a node that runs opens Zenoh: reading settings (an offline command's, a test's) does not
    # import it until a Zenoh config is asked for.
    from services.settings.zenoh import zenoh_config

    return zenoh_config(**kwargs)


class RouterConfig(NodeConfig):
    connect: list[str] | None = Field(None, description="other routers to chain to")
    listen: Annotated[list[str] | None, Fallback(DEFAULT_CONNECT)] = Field(None, description="endpoints to listen on")

    def zenoh(self):
        listen = self.listen
        if listen is None and self.zenoh_config is None:
            listen = [DEFAULT_CONNECT]
        return _zenoh_config(mode="router", connect=self.connect or (), listen=listen or (),
                             zenoh_config_file=self.zenoh_config)


class AlarmsConfig(NodeConfig):
    gearbox: GearboxPattern = "*"
    duration: float | None = Field(None, gt=0.0)
    count: int | None = Field(None, ge=1, description="exit after this many alarms")


class ReplayConfig(NodeConfig):
    file: Path
    speed: Speed = Field(1.0, description="multiple of the recorded pace; inf = as fast as possible")
    keys: list[str] = Field(default_factory=list, description="key expressions to replay; empty = all")
    loop: bool = Field(False, description="start again at the end, until stopped")
    linger: float = Field(0.5, ge=0.0, description="seconds to wait after the last message before closing")


def add_router_arguments(parser) -> None:
    """`gearmon router`'s flags."""
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", default=None,
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, or the --zenoh-config file's)",
    )
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", default=None,
        help="another router to chain to (repeatable)",
    )
    parser.add_argument("--zenoh-config", metavar="FILE.json5", default=None,
                        help="zenoh configuration file passed through (TLS, access control, endpoints)")
    add_config_argument(parser)


def add_alarms_arguments(parser) -> None:
    """`gearmon alarms`' flags."""
    parser.add_argument("--gearbox", default=None, metavar="PATTERN",
                        help=default_help(AlarmsConfig, "gearbox", "gearbox id or pattern (gb-*, *)"))
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S seconds")
    parser.add_argument("--count", type=int, default=None, metavar="N", help="exit after N alarms")
    add_session_arguments(parser)
    add_config_argument(parser)


def add_replay_arguments(parser) -> None:
    """`gearmon replay`'s flags."""
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="the recording to replay")
    parser.add_argument("--speed", default=None, metavar="{1,N,max}",
                        help="multiple of the recorded pace, or 'max' for as fast as possible (default: 1)")
    parser.add_argument("--keys", action="append", default=None, metavar="PATTERN",
                        help="replay only the channels this key expression includes (repeatable; default: all)")
    parser.add_argument("--loop", action="store_true", default=None, help="start again at the end, until stopped")
    add_session_arguments(parser)
    add_config_argument(parser)

"""What every node shares (how it reaches Zenoh, its log level) and the settings of the nodes that
need little more: the router, the alarm printer, the replay of a recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.settings.fields import DEFAULT_CONNECT, Fallback, GearboxPattern, LogLevel, Speed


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

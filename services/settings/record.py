"""Settings of `gearmon record` (services/nodes/record.py, services/recording/).

Not imported by ``services.settings`` itself (SECTIONS names it): its defaults are the writer's
(services/recording/writer.py), which loads mcap, and no other command needs to pay for that.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from schemas import keys
from services.recording.writer import DEFAULT_CHUNK_SIZE, DEFAULT_COMPRESSION, DEFAULT_FLUSH_INTERVAL
from services.settings.node import NodeConfig


class RecordConfig(NodeConfig):
    """Settings of `gearmon record`."""

    out: Path
    keys: str = Field(f"{keys.ROOT}/**", description="key expression to record")
    rotate_size: float | None = Field(None, gt=0, description="MB per file before the next one starts")
    rotate_time: float | None = Field(None, gt=0, description="seconds per file before the next one starts")
    compression: Literal["none", "lz4", "zstd"] = Field(DEFAULT_COMPRESSION, description="chunk compression")
    chunk_size: int = Field(DEFAULT_CHUNK_SIZE, gt=0, description="bytes at which a chunk is closed")
    flush_interval: float = Field(DEFAULT_FLUSH_INTERVAL, gt=0, description="seconds at most between flushes")
    state_timeout: float = Field(1.0, ge=0, description="seconds to wait for the monitors' state")
    inbox: int = Field(1024, ge=1, description="messages waiting for the writer at most; a full inbox paces the publishers")
    duration: float | None = Field(None, gt=0, description="stop by itself after this many seconds")
    status_period: float = Field(1.0, gt=0, description="wall seconds between the status messages of each gearbox")

    @field_validator("keys")
    @classmethod
    def _key_expression(cls, v: str) -> str:
        # zenoh's own parser says what a key expression is; a node's settings load zenoh anyway
        # (NodeConfig builds its Zenoh config), reading this module does not.
        from services.settings.zenoh import key_expression

        key_expression(v)
        return v

    @model_validator(mode="after")
    def _one_rotation(self) -> "RecordConfig":
        if self.rotate_size is not None and self.rotate_time is not None:
            raise ValueError("give at most one of rotate_size and rotate_time")
        return self

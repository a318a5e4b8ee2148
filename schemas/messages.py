"""pydantic models of every gearmon message.

Low-rate messages travel as JSON (``model.model_dump_json()``); the acceleration chunk travels in the
binary layout of :mod:`schemas.accel_chunk` and this module holds its decoded form. Every message
carries ``schema_version``; a reader rejects a version it does not know rather than guess.

A field that may be null is left out of the JSON when it is (``model_dump_json`` here drops it, and
a non-finite feature value too): absent means null, and the schema gives every field one JSON type,
which is what the plotting tools' schema parsers accept (docs/ecosystem.md). Readers of 0.1.0, which
wrote ``null``, read both: every such field defaults to None.
The JSON Schema files in ``schemas/json/`` are generated from these models (``python -m
schemas.generate``) and a test fails when they drift.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_serializer, field_validator

from schemas.keys import GEARBOX_ID_PATTERN, check_gearbox_id

SCHEMA_VERSION = 1

Direction = Literal["above", "below"]
Transition = Literal["raised", "cleared"]
Severity = Literal["warning", "alarm"]
# Nodes that produce a gearbox's data: the simulator, `gearmon ingest` (a measurement file), and a
# live acquisition publishing through services.nodes.sensor.SensorPublisher.
SourceRole = Literal["sim", "ingest", "sensor"]
SOURCE_ROLES = ("sim", "ingest", "sensor")

# A gearbox id is one key-expression chunk: no '/', no wildcard or reserved characters. The rule is
# schemas.keys' (the pattern for the JSON Schema, the check itself for every message read).
GearboxId = Annotated[str, Field(pattern=GEARBOX_ID_PATTERN), AfterValidator(check_gearbox_id)]


class Message(BaseModel):
    """Common base: strict about unknown fields so a misspelt producer is caught at the boundary."""

    # Every field is written on the wire, so the published schema marks defaulted fields required too.
    model_config = ConfigDict(extra="forbid", frozen=True, json_schema_serialization_defaults_required=True)

    schema_version: Literal[1] = Field(
        SCHEMA_VERSION, description="Version of this message's schema; readers reject unknown versions."
    )

    def model_dump_json(self, **kwargs) -> str:
        """The message as it travels: a field that is None is left out (absent means null)."""
        kwargs.setdefault("exclude_none", True)
        return super().model_dump_json(**kwargs)


class AccelChunk(Message):
    """A block of consecutive acceleration samples from one sensor (decoded form of the binary chunk)."""

    first_index: int = Field(..., ge=0, description="Sample index of samples[0], counted from the stream start.")
    sample_rate: float = Field(..., gt=0, description="Samples per second (Hz).")
    sensor_time_s: float = Field(
        ..., description="Sensor time of samples[0] in seconds from the stream start (first_index / sample_rate when stationary)."
    )
    units: str = Field("m/s^2", max_length=12, description="Physical unit of the samples (ASCII, at most 12 bytes).")
    samples: list[float] = Field(..., description="float32 samples in time order.")

    @field_validator("units")
    @classmethod
    def _ascii_units(cls, v: str) -> str:
        if not v.isascii():
            raise ValueError("units must be ASCII")
        return v


class Tach(Message):
    """Tach pulses (one per pinion revolution) found in a block of samples of one gearbox."""

    gearbox: GearboxId = Field(...)
    sample_rate: float = Field(..., gt=0, description="Samples per second (Hz) of the accel stream.")
    block_start_index: int = Field(..., ge=0, description="First sample index covered by this message.")
    block_end_index: int = Field(..., ge=0, description="One past the last sample index covered.")
    pulse_indices: list[int] = Field(
        default_factory=list, description="Absolute sample indices where a pinion revolution starts."
    )


class FeatureSample(Message):
    """The features of one window of one gearbox."""

    gearbox: GearboxId = Field(...)
    window_index: int = Field(..., ge=0, description="Window number, counted from 0 at the stream start.")
    window_start_index: int = Field(..., ge=0, description="Sample index of the window's first sample.")
    window_start_s: float = Field(..., description="Sensor time (s) of the window's first sample.")
    window_end_s: float = Field(..., description="Sensor time (s) just after the window's last sample.")
    phase: Literal["learning", "monitoring"] = Field(
        ..., description="'learning': phase I (baseline being estimated); 'monitoring': phase II."
    )
    values: dict[str, float | None] = Field(
        ..., description="Feature name -> value; a value that is not finite is left out."
    )

    @field_serializer("values")
    def _finite_values(self, values: dict[str, float | None]) -> dict[str, float]:
        return {name: value for name, value in values.items() if value is not None}


class ChartPoint(Message):
    """One control-chart update (phase II) for one window of one gearbox."""

    gearbox: GearboxId = Field(...)
    chart: str = Field(..., description="Chart name as configured, e.g. 'ewma' or 'shewhart'.")
    feature: str = Field(..., description="Feature the chart watches, e.g. 'std'.")
    window_index: int = Field(..., ge=0)
    window_start_s: float
    window_end_s: float
    x: float = Field(..., description="The feature value fed to the chart.")
    statistic: float = Field(..., description="The charted statistic (x itself for X-bar, z for EWMA, S+/S- for CUSUM).")
    cl: float = Field(..., description="Centre line.")
    ucl: float = Field(..., description="Upper control limit.")
    lcl: float | None = Field(None, description="Lower control limit (absent for an upper one-sided chart).")
    out_of_control: bool
    direction: Direction | None = Field(
        None, description="Side of the limits the statistic is on when out of control (absent when in control)."
    )
    extra: dict[str, Any] = Field(
        default_factory=dict, description="Chart-specific extras (e.g. CUSUM S+ and S-).",
        json_schema_extra={"properties": {
            "c_plus": {"type": "number", "description": "CUSUM: the upper sum S+."},
            "c_minus": {"type": "number", "description": "CUSUM: the lower sum S-."},
            "n_plus": {"type": "integer", "minimum": 0, "description": "CUSUM: windows since S+ left 0."},
            "n_minus": {"type": "integer", "minimum": 0, "description": "CUSUM: windows since S- left 0."},
            "rules": {"type": "array", "items": {"type": "string"},
                      "description": "Shewhart: the run rules that fired at this point."},
        }},
    )


class Alarm(Message):
    """A chart going out of control (raised) or coming back (cleared). Published on transitions only."""

    gearbox: GearboxId = Field(...)
    chart: str
    feature: str
    window_index: int = Field(..., ge=0, description="Window at which the transition happened.")
    window_start_s: float = Field(..., description="Sensor time (s from stream start) of the window's first sample.")
    window_end_s: float = Field(..., description="Sensor time (s from stream start) just after the window's last sample.")
    statistic: float
    cl: float
    ucl: float
    lcl: float | None = Field(None, description="Lower control limit (absent for an upper one-sided chart).")
    direction: Direction = Field(
        ..., description="Side of the centre line the statistic is on (for a rule without a side: statistic vs cl)."
    )
    transition: Transition
    severity: Severity = Field(
        ..., description="'alarm' for a raised machine alarm, 'warning' for a cleared one (back in control)."
    )
    member: str | None = Field(
        None, description="Monitor group: the member (node id) that published it; absent outside a group.")
    term: int | None = Field(
        None, ge=1, description="Monitor group: the publisher's ownership term of the gearbox (1 for its first "
        "owner, one more at each change of owner); two members that both publish for a gearbox (a network "
        "partition) are told apart by member, the later owner by the larger term.")

    def line(self) -> str:
        """The alarm as one line a person reads (`gearmon up`, `gearmon analyze`, the viewer's log):
        transition, gearbox, chart(feature), window and its sensor-time span, statistic, side, limits."""
        lcl = "-" if self.lcl is None else f"{self.lcl:.5g}"
        return (f"{self.transition.upper():8} {self.gearbox} {self.chart}({self.feature}) window {self.window_index} "
                f"[{self.window_start_s:.3f}, {self.window_end_s:.3f}) s: {self.statistic:.5g} {self.direction} "
                f"(limits {lcl} .. {self.ucl:.5g}, cl {self.cl:.5g})")


# The counters the nodes publish in their status (a node may add others): named in the schema so
# that a plotting tool offers them as fields.
NODE_COUNTERS = {
    "chunks": "acceleration chunks produced (sim) or accepted (monitor)",
    "samples": "samples produced or accepted",
    "tach_pulses": "sim: tach pulses published",
    "late_chunks": "sim: chunks published later than their pace",
    "windows": "monitor: windows evaluated",
    "alarms": "monitor: alarms raised",
    "rejected": "monitor: messages rejected as malformed",
    "gaps": "monitor: jumps in the sample index",
    "missed_samples": "monitor: samples missing in those jumps",
    "stale": "monitor: times the stream fell silent",
    "restarts": "monitor: times the stream started again from index 0",
    "tach": "monitor: tach messages accepted",
    "silences": "monitor: silences of a source that said it stopped",
    "errors": "monitor: errors while handling a message",
    "derived_revolutions": "monitor, derived tach: revolutions found in the signal (the tach pulses derived)",
    "derived_locks": "monitor, derived tach: times the mesh harmonic was found and followed",
    "derived_lost_locks": "monitor, derived tach: times it was lost (the synchronous features pause)",
    "derived_failed_searches": "monitor, derived tach: searches (8 revolutions each) that found no harmonic",
    "takeovers": "monitor group: times this gearbox was taken over by the member that publishes the status",
    "takeovers_without_replica": "monitor group: takeovers with no state of the previous owner (restarted from "
                                 "the state dir, or phase I again)",
    "handover_missed_samples": "monitor group: samples not carried over at takeovers (after the last replica, "
                               "before the oldest message kept)",
    "handover_missed_windows": "monitor group: windows those samples would have made",
    "handover_replayed_chunks": "monitor group: accel chunks replayed at takeovers from the standby's copy",
}


class GroupMembership(BaseModel):
    """Where a monitor stands in its monitor group (``gearmon monitor --group``), in its status."""

    model_config = ConfigDict(extra="forbid", frozen=True, json_schema_serialization_defaults_required=True)

    name: str = Field(..., description="The group's name.")
    member: str = Field(..., description="This member's id (its node id).")
    term: int = Field(..., ge=1, description="This member's ownership term of the gearbox (see Alarm.term).")
    members: int = Field(..., ge=1, description="Live members of the group as this member sees them, itself included.")
    owned: list[str] = Field(default_factory=list, description="Every gearbox this member owns (monitors).")
    standby: list[str] = Field(
        default_factory=list, description="Every gearbox this member stands by for: it keeps the owner's replica "
        "and the recent data, to take over when the owner goes.")


class NodeStatus(Message):
    """Periodic health of a node for one gearbox. A sensor fault is distinct from a machine alarm."""

    gearbox: GearboxId = Field(...)
    node: str = Field(..., description="Node id (role and a unique suffix), e.g. 'monitor-3f2a'.")
    role: Literal["sim", "ingest", "sensor", "monitor", "record", "view", "replay"]
    state: Literal["starting", "running", "learning", "monitoring", "stopped"]
    sensor_fault: bool = Field(
        False, description="True while the incoming data is bad (gaps, non-finite samples, undecodable payloads)."
    )
    faults: list[str] = Field(default_factory=list, description="Human-readable reasons for sensor_fault.")
    node_faults: list[str] = Field(
        default_factory=list,
        description="Problems of the node itself, not of the data (e.g. a monitor that cannot save its state); "
        "it goes on working.",
    )
    counters: dict[str, int] = Field(
        default_factory=dict,
        description="Monotonic counters, e.g. chunks, samples, windows, alarms, rejected, gaps, missed_samples.",
        json_schema_extra={"properties": {
            name: {"type": "integer", "minimum": 0, "description": text} for name, text in NODE_COUNTERS.items()
        }},
    )
    last_index: int | None = Field(None, description="Last sample index seen or produced (absent before the first).")
    wall_time_s: float = Field(..., description="Unix time (s) when the status was published.")
    group: GroupMembership | None = Field(
        None, description="A monitor in a monitor group: the group, this member, what it owns and stands by for.")


class MonitorState(Message):
    """Answer of the ``gearmon/<gearbox>/state`` queryable and the monitor's saved state file."""

    gearbox: GearboxId = Field(...)
    node: str
    phase: Literal["learning", "monitoring"]
    baseline: dict[str, Any] | None = Field(None, description="The baseline (diagnostics.baseline.Baseline as JSON), once learned.")
    monitor: dict[str, Any] = Field(
        ..., description="ConditionMonitor state (chart states, counters, partial window) as JSON; restores exactly."
    )
    counters: dict[str, int] = Field(default_factory=dict)
    source_stopped: bool = Field(
        False, description="The gearbox's source said it stopped (a simulator's 'stopped' status) and has sent no "
        "accel since: its silence is the end of a stream, not a dead sensor (a restarted monitor does not report it stale).",
    )
    term: int | None = Field(
        None, ge=1, description="Monitor group: the ownership term of the member that made this state (Alarm.term).")


class Source(Message):
    """Answer of the ``gearmon/<gearbox>/source`` queryable: what produces a gearbox's data and how,
    so that a recording says what made it. For the simulator: its whole configuration, from which
    the same run can be made again (the same seed gives the same samples); for `gearmon ingest`:
    the file and channel; for a live sensor: what its acquisition says of itself."""

    gearbox: GearboxId = Field(...)
    node: str = Field(..., description="Node id of the source, e.g. 'sim-3f2a'.")
    role: SourceRole = Field(
        ..., description="What the source is; 'sim': gearmon sim (gearmodel.gearbox.Gearbox); 'ingest': gearmon "
        "ingest publishing a measurement file; 'sensor': a live acquisition (services.nodes.sensor.SensorPublisher).")
    gearmon_version: str = Field(..., description="Version of the gearmon package that produced the data.")
    sample_rate: float = Field(..., gt=0, description="Samples per second (Hz) of the accel stream.")
    chunk: int = Field(..., ge=1, description="Samples per published accel chunk (at most).")
    units: str = Field("m/s^2", max_length=12, description="Physical unit of the samples.")
    speed: float | None = Field(None, gt=0, description="Multiple of real time it publishes at; absent: as fast as it can (or live).")
    duration_s: float | None = Field(None, description="Sensor seconds it publishes before it stops; absent: until stopped.")
    dof: str | None = Field(None, description="sim: the measured degree of freedom of the model, e.g. 'y1'.")
    crack: float | None = Field(None, ge=0, lt=1, description="sim: crack level after the onset, as a fraction (0.10 = 10 %).")
    onset_s: float | None = Field(None, ge=0, description="sim: sensor time (s) from which the crack is present.")
    noise_var: float | None = Field(None, ge=0, description="sim: variance of the added measurement noise ((m/s^2)^2).")
    seed: int | None = Field(None, ge=0, description="sim: seed of the measurement noise.")
    parameters: dict[str, Any] | None = Field(None, description="sim: the model's parameters (gearmodel.parameters.GearParameters as JSON).")
    realism: dict[str, Any] = Field(
        default_factory=dict,
        description="sim: the simulator's realism options that differ from the paper's (services.settings.Realism "
                    "field names: crack_profile, antialias, speed_fluctuation, tach_offset, ...); empty: the paper's stream.",
    )
    file: str | None = Field(None, description="ingest: the measurement file published.")
    channel: str | None = Field(None, description="ingest: the file's channel this gearbox's stream is.")
    first_index: int | None = Field(None, ge=0, description="ingest: the file's sample index of the stream's first sample.")
    description: dict[str, Any] = Field(
        default_factory=dict, description="What the source says of itself beyond this (a sensor's model, position, "
        "sensitivity, the DAQ, the machine): free-form.")
    started_wall_time_s: float = Field(..., description="Unix time (s) when the source started.")


# name -> model, for the JSON Schema generator and for readers that dispatch on the key.
MESSAGES: dict[str, type[Message]] = {
    "accel_chunk": AccelChunk,
    "tach": Tach,
    "feature_sample": FeatureSample,
    "chart_point": ChartPoint,
    "alarm": Alarm,
    "node_status": NodeStatus,
    "monitor_state": MonitorState,
    "source": Source,
}

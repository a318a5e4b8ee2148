"""A monitor group over Zenoh: membership, ownership, replicas to the standby, takeover, handover.

``gearmon monitor --group NAME``: every member declares the liveliness token
``gearmon/@group/NAME/member/<member>`` (its node id) and follows the others' with a liveliness
subscriber (history included). A gearbox seen on the data keys of the pattern is owned by the
member that ranks first for it (services.group.rendezvous) and stood by for by the second; every
member computes the same from the same set of tokens, with no coordinator.

The owner monitors the gearbox as a monitor without a group does and, while it has a standby,
publishes the gearbox's MonitorState on ``gearmon/@group/NAME/replica/<gearbox>`` every replica
period and at every save (alarm transitions included); the attachment carries the state's next
sample index and whether it is the owner's last (a handover). The standby keeps the latest replica
and the gearbox's data since it (services.group.handover). When the owner's token goes (a stop,
kill -9: the router drops the session's tokens with its link), the standby restores the replica,
replays the data kept and goes on, publishing no window and no alarm transition twice. A member
that joins takes its share: the previous owner hands each gearbox over (its final replica), and
the new owner, which kept the data meanwhile, continues from it.
"""

from __future__ import annotations

import time
from functools import partial

import zenoh

from schemas import keys
from schemas.messages import GroupMembership
from services.group import rendezvous
from services.group.handover import StandbyCopy, Takeover

OWNER, STANDBY = "owner", "standby"
# Replicas and membership changes waiting between zenoh and the loop (drained every loop turn).
REPLICA_INBOX = 4096
MEMBER_INBOX = 256
# Owned gearboxes checked for a due replica per loop turn, as the node's housekeeping does.
REPLICA_BUDGET = 4
# Wall seconds the first look at the group's members may take, before the token is declared.
MEMBERS_WAIT = 2.0
_KEPT_TOPICS = ("accel", "tach", "alarm", "feature")
_UNKNOWN = object()


def member_of(key) -> str:
    """The member id of a member token's key."""
    return str(key).rsplit("/", 1)[1]


def _window_of(message) -> int | None:
    """The window index of a message a GearboxStream's flush makes: an Alarm (a model) or the call
    that builds a feature or chart point (a functools.partial over the monitor's event)."""
    index = getattr(message, "window_index", None)
    if index is None and isinstance(message, partial) and message.args:
        index = getattr(message.args[0], "window_index", None)
    return index


class MonitorGroup:
    """This member's view of its group, hooked into a services.nodes.monitor.MonitorNode: the node asks
    :meth:`route` what a key of a gearbox is, calls :meth:`replicate` at every save and
    :meth:`membership` for every status; the loop calls :meth:`poll` every turn and :meth:`leave`
    at the end."""

    def __init__(self, node, session, name: str, replica_period: float, handover_wait: float):
        self.node = node
        self.session = session
        self.name = name
        self.member = node.node
        self.replica_period = replica_period
        self.handover_wait = handover_wait
        self.members: set[str] = {self.member}
        self.roles: dict[str, str | None] = {}
        self.copies: dict[str, StandbyCopy] = {}
        self.waiting: dict[str, float] = {}  # owned, waiting for the predecessor's state until then
        self.terms: dict[str, int] = {}  # the term this member owned each gearbox with, last
        self._replica_due: dict[str, float] = {}
        self._publishers: dict[str, object] = {}
        self._cursor = -1
        self._lists: tuple[list[str], list[str]] | None = None  # (owned, standby), until a role changes
        self.foreign_replicas = 0  # replicas of a gearbox this member owns (another member thinks it does)
        self.token = self._replicas = self._liveliness = None
        node.group = self

    # -- membership -----------------------------------------------------------------------------

    def start(self) -> None:
        """Subscribe to the group's replicas and members, then announce this member. The data
        subscriber must already be declared: whatever the others hand over on seeing the token
        finds this member listening."""
        s = self.session
        self._replicas = s.declare_subscriber(keys.group_replica(self.name), zenoh.handlers.FifoChannel(REPLICA_INBOX),
                                              allowed_origin=zenoh.Locality.REMOTE)
        prefix = keys.group_member(self.name)
        for reply in s.liveliness().get(prefix, timeout=MEMBERS_WAIT):
            if reply.ok is not None:
                self.members.add(member_of(reply.ok.key_expr))
        self._liveliness = s.liveliness().declare_subscriber(prefix, zenoh.handlers.FifoChannel(MEMBER_INBOX),
                                                             history=True)
        self.token = s.liveliness().declare_token(keys.group_member(self.name, self.member))
        others = sorted(self.members - {self.member})
        self.node._say(f"group {self.name}: member {self.member}"
                       + (f" with {', '.join(others)}" if others else ", the first"))

    def leave(self) -> None:
        """A graceful stop: the last replica of every owned gearbox to its standby, then the token
        goes (the standbys take over from those replicas, with nothing missed)."""
        if len(self.members) > 1:
            for stream in list(self.node.streams.values()):
                self._publish_replica(stream, final=True)
        if self.token is not None:
            self.token.undeclare()
            self.token = None
        for sub in (self._liveliness, self._replicas):
            if sub is not None:
                sub.undeclare()
        self._liveliness = self._replicas = None

    def role(self, gearbox: str) -> str | None:
        ranked = rendezvous.ranking(self.members, gearbox)
        if ranked[0] == self.member:
            return OWNER
        if len(ranked) > 1 and ranked[1] == self.member:
            return STANDBY
        return None

    # -- the node's hooks -----------------------------------------------------------------------

    def route(self, topic: str, gearbox: str):
        """What a key of ``gearbox`` is to this member: "own" (the node's own route: its stream),
        ("hold", the copy's keep) for data and output this member keeps as standby (or as the owner
        still waiting for its predecessor's state), or None (not this member's business)."""
        if not keys.is_gearbox_id(gearbox):
            return "own" if topic in ("accel", "tach") else None  # the node counts it
        role = self.roles.get(gearbox, _UNKNOWN)
        if role is _UNKNOWN:
            if topic not in ("accel", "tach"):
                return None  # a gearbox is discovered from its data
            role = self._assign(gearbox, time.monotonic())
        if role == OWNER and gearbox not in self.waiting:
            if topic not in ("accel", "tach"):
                return None
            if gearbox not in self.node.streams:  # evicted, or refused: made again as the node does
                self.take_over(gearbox, time.monotonic())
            return "own"
        copy = self.copies.get(gearbox)
        if copy is None or topic not in _KEPT_TOPICS:
            return None
        return "hold", partial(copy.keep, topic)

    def replicate(self, stream, state_json: str | None = None) -> None:
        """A gearbox's state was saved (or an alarm transition went out): its replica to the standby
        (``state_json``: the state's text when the save already built it)."""
        if self.roles.get(stream.gearbox) == OWNER and len(self.members) > 1:
            self._publish_replica(stream, state_json=state_json)

    def membership(self, stream) -> GroupMembership:
        if self._lists is None:
            owned = sorted(g for g, r in self.roles.items() if r == OWNER and g not in self.waiting)
            self._lists = owned, sorted(g for g, r in self.roles.items() if r == STANDBY)
        return GroupMembership(name=self.name, member=self.member, term=stream.term or 1,
                               members=len(self.members), owned=self._lists[0], standby=self._lists[1])

    # -- the loop -------------------------------------------------------------------------------

    def poll(self, now: float) -> None:
        """Membership changes, replicas that came, handover waits that ended, replicas due."""
        changed = False
        while (sample := self._liveliness.try_recv()) is not None:
            member = member_of(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT and member not in self.members:
                self.members.add(member)
                changed = True
            elif sample.kind == zenoh.SampleKind.DELETE and member != self.member and member in self.members:
                self.members.discard(member)
                changed = True
        if changed:
            self.rebalance(now)
        while (sample := self._replicas.try_recv()) is not None:
            self._replica(sample, now)
        if self.waiting:
            for gearbox, deadline in list(self.waiting.items()):
                if now >= deadline:
                    self.take_over(gearbox, now)
        if len(self.members) > 1:
            self._replicate_due(now)

    def rebalance(self, now: float) -> None:
        """The members changed: every known gearbox's role again; only those whose role changed move."""
        moved = {OWNER: [], STANDBY: [], "released": []}
        for gearbox in list(self.roles):
            old, new = self.roles[gearbox], self.role(gearbox)
            if old == new:
                continue
            self.roles[gearbox] = new
            self._lists = None
            self.node.forget_routes(gearbox)
            if old == OWNER:
                if self.waiting.pop(gearbox, None) is None:
                    self.release(gearbox, keep=new == STANDBY)
                    moved["released"].append(gearbox)
            if new == OWNER:
                copy = self.copies.setdefault(gearbox, StandbyCopy(gearbox))
                moved[OWNER].append(gearbox)
                if copy.replica is not None:
                    self.take_over(gearbox, now)  # the standby of a member that went
                else:
                    self.waiting[gearbox] = now + self.handover_wait
            elif new == STANDBY:
                self.copies.setdefault(gearbox, StandbyCopy(gearbox))
                moved[STANDBY].append(gearbox)
            else:
                self.copies.pop(gearbox, None)
        self.node._say(f"group {self.name}: {len(self.members)} members ({', '.join(sorted(self.members))}); "
                       f"{len(moved[OWNER])} gearboxes gained, {len(moved['released'])} handed over, "
                       f"{len(moved[STANDBY])} newly stood by for")

    def _assign(self, gearbox: str, now: float) -> str | None:
        """A gearbox seen for the first time: its role; an owned one waits for its predecessor's state."""
        role = self.roles[gearbox] = self.role(gearbox)
        self._lists = None
        self.node.forget_routes(gearbox)
        if role in (OWNER, STANDBY):
            self.copies.setdefault(gearbox, StandbyCopy(gearbox))
        if role == OWNER:
            self.waiting[gearbox] = now + self.handover_wait
        return role

    def _replica(self, sample, now: float) -> None:
        gearbox = member_of(sample.key_expr)
        if not keys.is_gearbox_id(gearbox):
            return
        role = self.roles.get(gearbox, _UNKNOWN)
        if role is _UNKNOWN:
            role = self._assign(gearbox, now)
        if role == OWNER and gearbox not in self.waiting:
            self.foreign_replicas += 1
            return
        copy = self.copies.get(gearbox)
        if copy is None:
            return
        next_index, final = None, False
        if sample.attachment is not None:
            index, _, flag = sample.attachment.to_bytes().decode("ascii", "replace").partition(" ")
            next_index = int(index) if index.isdigit() else None
            final = flag == "final"
        copy.keep_replica(sample.payload.to_bytes(), next_index, final)
        if role == OWNER and final:
            # The predecessor has let the gearbox go. A periodic replica it sent before it saw this
            # member is kept but not acted on: it still owns the gearbox until it hands it over
            # (or until handover_wait ends: then it is gone and that replica is the best there is).
            self.take_over(gearbox, now)

    def _replicate_due(self, now: float) -> None:
        order = self.node._order  # the node's gearboxes in the order first seen (its housekeeping's)
        if not order:
            return
        for _ in range(min(REPLICA_BUDGET, len(order))):
            self._cursor = (self._cursor + 1) % len(order)
            stream = self.node.streams[order[self._cursor]]
            if now >= self._replica_due.get(stream.gearbox, 0.0):
                if stream.due():
                    self.node.process(stream)  # what its last chunks made goes out before its state
                self.replicate(stream)

    def _publish_replica(self, stream, final: bool = False, state_json: str | None = None) -> bytes:
        g = stream.gearbox
        pub = self._publishers.get(g)
        if pub is None:
            pub = self._publishers[g] = self.session.declare_publisher(
                keys.group_replica(self.name, g), encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        payload = (state_json if state_json is not None else stream.state().model_dump_json()).encode()
        next_index = stream.monitor.next_index
        attachment = f"{'' if next_index is None else next_index} {'final' if final else 'live'}"
        pub.put(payload, attachment=attachment)
        self._replica_due[g] = time.monotonic() + self.replica_period
        return payload

    # -- ownership changes ----------------------------------------------------------------------

    def release(self, gearbox: str, keep: bool) -> None:
        """This member no longer owns ``gearbox`` (a member joined that ranks first): the features
        of windows already made go out, then its last replica to the new owner, then the stream
        goes. ``keep``: this member is now the standby, its own last replica the one it keeps."""
        node = self.node
        stream = node.streams.get(gearbox)
        if stream is None:
            return
        if stream.due():
            node.process(stream)
        node.send()
        payload = self._publish_replica(stream, final=True)
        next_index = stream.monitor.next_index
        node.drop(stream)
        if gearbox in self._publishers:
            self._publishers.pop(gearbox).undeclare()
        if keep:
            self.copies.setdefault(gearbox, StandbyCopy(gearbox)).keep_replica(payload, next_index, final=True)

    def take_over(self, gearbox: str, now: float) -> None:
        """Own ``gearbox`` from now: restore the replica kept (if any), replay the data kept after it,
        publishing nothing the previous owner already published, then go on live."""
        node = self.node
        self.waiting.pop(gearbox, None)
        self._lists = None
        copy = self.copies.pop(gearbox, None) or StandbyCopy(gearbox)
        plan = copy.takeover()
        node.forget_routes(gearbox)
        stream = node.stream(gearbox, saved=plan.state)
        if stream is None:
            return  # refused (max_gearboxes): counted by the node, tried again at its next data
        stream.member = self.member
        stream.term = self.terms[gearbox] = max(plan.term, self.terms.get(gearbox, 0))
        # A previous owner is known by its state or by its output; none: a gearbox new to the group.
        succeeded = plan.state is not None or plan.had_owner or copy.replicas > 0
        missed_windows = plan.missed_windows(stream.monitor.config.window)
        if succeeded:
            stream.count("takeovers")
            stream.count("takeovers_without_replica", int(plan.state is None))
            stream.count("handover_missed_samples", plan.missed_samples)
            stream.count("handover_missed_windows", missed_windows)
        replayed = self._replay(stream, plan, now)
        if succeeded:
            stream.count("handover_replayed_chunks", replayed)
        stream.monitor.assume_alarms(plan.alarm_states())
        if plan.state is not None:
            self.node._say(
                f"{gearbox}: taken over (term {stream.term}) from the state of {plan.state.node} at sample "
                f"{copy.replica_next}, {replayed} chunks replayed; not carried over: {plan.missed_samples} samples "
                f"({missed_windows} windows)")
        elif succeeded:
            self.node._say(f"{gearbox}: taken over (term {stream.term}) with no state of the previous owner"
                           + (f" ({plan.problem})" if plan.problem else "") + f", {replayed} chunks replayed")
        else:
            self.node._say(f"{gearbox}: owned (term {stream.term}), new to the group: no previous owner's state "
                           f"came within {self.handover_wait:g} s; {replayed} chunks kept meanwhile replayed")
        if len(self.members) > 1:
            self._replica_due[gearbox] = 0.0  # the new standby's copy at once
        node.publish_status(stream)

    def _replay(self, stream, plan: Takeover, now: float) -> int:
        chunks = 0
        for topic, payload in plan.replay:
            if topic == "accel":
                chunks += 1
                stream.heard(now)
                try:
                    stream.accept_accel(payload)
                except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                    self.node.failed(stream, exc)
                if stream.due():
                    self._flush_replayed(stream, plan)
            else:
                stream.accept_tach(payload)
        return chunks

    def _flush_replayed(self, stream, plan: Takeover) -> None:
        """Publish what the replayed data makes, but not what the previous owner already did."""
        try:
            out = []
            for topic, chart, message in stream.flush():
                if topic == "alarm":
                    if plan.already_out("alarm", message.window_index, message):
                        continue
                    plan.published(message)
                elif plan.already_out(topic, _window_of(message)):
                    continue
                out.append((topic, chart, message))
            self.node.publish(stream, out)
        except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
            self.node.failed(stream, exc)

"""Alarm transitions exactly once across a monitor restart.

A monitor killed (SIGKILL) a few seconds after it raised an alarm, and restarted on the same state
dir, used to publish ``raised`` again (window 100, then 146) with no ``cleared`` between: the
state it restored was saved before the alarm. Here a simulator with a developing crack, a router
and the monitor run as processes; the periodic save is set to 60 s so that only what the monitor
saves at an alarm transition can carry the alarm across the kill.
"""

from __future__ import annotations

import zenoh

from schemas import keys
from schemas.messages import Alarm, ChartPoint
from test_reliability_harness import Node, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

ONSET = 4.0


def test_a_monitor_killed_after_an_alarm_does_not_raise_it_again_when_restarted(tmp_path):
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    settings = tmp_path / "gearmon.toml"
    settings.write_text("[monitor]\nsave_period = 60.0\n")
    args = ["monitor", "--gearbox", "g1", "--state-dir", str(tmp_path / "state"), "--config", str(settings), *connect]
    alarms: list[Alarm] = []
    charts: list[ChartPoint] = []
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10)
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber(keys.alarm("g1"), lambda s: alarms.append(
                Alarm.model_validate_json(s.payload.to_bytes())))
            session.declare_subscriber(keys.chart("g1", "shewhart"), lambda s: charts.append(
                ChartPoint.model_validate_json(s.payload.to_bytes())))

            def monitors() -> set[str]:
                return {str(r.ok.key_expr) for r in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)
                        if r.ok}

            first = Node(args, tmp_path, name="monitor-1").start()
            assert wait_for(lambda: monitors(), 30), first.stderr()
            with Node(["sim", "--gearbox", "g1", "--crack", "0.2", "--onset", str(ONSET), "--speed", "2",
                       "--duration", "60", *connect], tmp_path) as sim:
                assert wait_for(lambda: any(a.transition == "raised" and a.window_end_s > ONSET for a in alarms), 60), \
                    first.stderr()
                # 2 s of signal later (22 windows), long before the next periodic save: killed outright.
                raised_at = max(a.window_index for a in alarms if a.transition == "raised")
                assert wait_for(lambda: charts and charts[-1].window_index >= raised_at + 22, 30), first.stderr()
                before = monitors()
                first.proc.kill()
                first.wait(10)
                killed_after = len(alarms)
                second = Node(args, tmp_path, name="monitor-2").start()
                assert wait_for(lambda: monitors() - before, 30), second.stderr()
                charted = len(charts)
                assert wait_for(lambda: len(charts) >= charted + 60, 60), second.stderr()
                assert sim.alive()
            assert second.stop() == 0, second.stderr()
    assert "resumed from" in second.stderr() and "baseline learned" not in second.stderr(), second.stderr()
    # Per chart, transitions alternate: raised, cleared, raised... never raised twice in a row,
    # the kill and restart included.
    last: dict[tuple[str, str], str] = {}
    for alarm in alarms:
        key = (alarm.chart, alarm.feature)
        assert last.get(key, "cleared") != alarm.transition, (key, alarm.transition, alarm.window_index,
                                                              [(a.chart, a.window_index, a.transition) for a in alarms])
        last[key] = alarm.transition
    out_before = {(a.chart, a.feature) for a in alarms[:killed_after] if a.transition == "raised"}
    print(f"alarms across a SIGKILL {22}+ windows after the raise: {len(alarms)} transitions, "
          f"{killed_after} before the kill, charts out then: {sorted(out_before)}; none repeated")

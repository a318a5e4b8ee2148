"""A node asked to stop ends even when its stop stalls: after the grace period, or at a second signal."""

import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A "node" whose clean stop never finishes (as one whose session close hangs would): it sees the
# stop event, then blocks.
STALLED_NODE = textwrap.dedent(
    """
    import sys, threading
    from services.nodes.session import stop_event_on_signals
    stop = stop_event_on_signals(grace=float(sys.argv[1]) if sys.argv[1] != "none" else None)
    print("ready", flush=True)
    stop.wait()
    print("stopping", flush=True)
    threading.Event().wait()  # the stall
    """
)


def start(grace: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", STALLED_NODE, grace], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stalled_stop_ends_after_the_grace_period(signum):
    proc = start("0.5")
    sent = time.monotonic()
    proc.send_signal(signum)
    assert proc.stdout.readline().strip() == "stopping"
    assert proc.wait(30) == 128 + signum
    assert time.monotonic() - sent >= 0.5
    err = proc.stderr.read()
    assert f"not stopped 0.5 s after signal {signum}: exiting now" in err
    # Where it stalled, for the report: every thread's stack, the main thread's in the stall.
    assert "Current thread" in err or "Thread 0x" in err, err
    assert "in wait" in err, err


def test_a_second_signal_ends_a_stalled_stop_at_once():
    proc = start("none")  # no grace: only the second signal ends it
    proc.send_signal(signal.SIGINT)
    assert proc.stdout.readline().strip() == "stopping"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 128 + signal.SIGTERM
    assert "signal 15 again while stopping: exiting now" in proc.stderr.read()

"""Where the viewer's recording goes: a native viewer, the web viewer, a running viewer, an .rrd file.

Starts the `rerun` binary of the rerun-sdk wheel bound to 127.0.0.1 (and waits until it listens),
connects to a running viewer, writes a file, and closes what it started. A sink that cannot be
written is a SinkError (exit code 1); one that cannot be started, a ValueError naming it.
"""

from __future__ import annotations

import time
from pathlib import Path

import rerun as rr

from services.settings import ViewConfig

APPLICATION_ID = "gearmon"
RERUN_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


class SinkError(Exception):
    """A viewer sink that cannot be written (exit code 1, like any output that cannot be written)."""


def file_batcher():
    """Rerun's chunk batcher for a file-only view: flushed every 10 s of wall time or 8 MiB."""
    return rr.ChunkBatcherConfig(flush_tick=10.0, flush_num_bytes=8 << 20, flush_num_rows=1 << 20)


def rerun_executable() -> str:
    """The `rerun` binary shipped inside the rerun-sdk wheel."""
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


class Sinks:
    """Opens the Rerun sinks of a config on ``recording`` and closes what it started.

    ``serve-web`` runs the SDK's own `rerun` binary with ``--serve-web --bind 127.0.0.1``: in
    rerun-sdk 0.41 the in-process ``serve_web_viewer`` always binds every interface, the binary
    binds both its web server and its gRPC proxy where told.
    """

    def __init__(self, recording, config: ViewConfig):
        self.recording = recording
        self.config = config
        self.web_process = None
        self.description: list[str] = []
        sinks = []
        if config.sink == "spawn":
            self._start_native_viewer()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{config.grpc_port}/proxy"))
            self.description.append(f"native viewer on 127.0.0.1:{config.grpc_port}")
        elif config.sink == "serve-web":
            self._start_web_server()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{config.grpc_port}/proxy"))
            self.description.append(
                f"web viewer http://127.0.0.1:{config.web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A"
                f"{config.grpc_port}%2Fproxy"
            )
        elif config.sink == "connect":
            if not config.url or not config.url.startswith(RERUN_SCHEMES):
                raise ValueError(f"--connect: a Rerun URL starts with one of {RERUN_SCHEMES}, got {config.url!r}")
            sinks.append(rr.GrpcSink(config.url))
            self.description.append(f"viewer at {config.url}")
        if config.save is not None:
            sinks.append(rr.FileSink(str(config.save), write_footer=config.footer))
            self.description.append(f"file {config.save}")
        if not sinks:
            raise ValueError("no sink: give one of --spawn, --serve-web, --connect URL, or --save FILE.rrd")
        try:
            recording.set_sinks(*sinks)
        except RuntimeError as exc:  # rerun writes the first messages at once: /dev/full, a full disk
            raise SinkError(f"cannot write to {'; '.join(self.description)}: {exc}") from None

    def _start_native_viewer(self) -> None:
        """A native viewer on 127.0.0.1 (rr.spawn's would listen on every interface); one already
        listening on the port is reused. It is detached: it stays open after the view stops."""
        import subprocess

        if _listening(self.config.grpc_port):
            return
        process = subprocess.Popen(
            [rerun_executable(), "--bind", "127.0.0.1", "--port", str(self.config.grpc_port), "--hide-welcome-screen"],
            # Detached and silent: it outlives the view, and must not hold the view's output open.
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        what = "the native Rerun viewer (is there a display? else --serve-web or --save)"
        _wait_listening(process, self.config.grpc_port, what)
        # It listens before it opens its window, and without a display dies just after.
        try:
            process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            return
        raise ValueError(f"{what} exited with code {process.returncode}")

    def _start_web_server(self) -> None:
        import subprocess

        cmd = [
            rerun_executable(), "--serve-web", "--bind", "127.0.0.1",
            "--port", str(self.config.grpc_port), "--web-viewer-port", str(self.config.web_port),
        ]
        self.web_process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        _wait_listening(self.web_process, self.config.grpc_port,
                        f"rerun --serve-web (ports {self.config.web_port} and {self.config.grpc_port} free?)")

    def close(self) -> None:
        self.recording.flush(timeout_sec=5.0)
        self.recording.disconnect()  # writes the .rrd footer
        if self.web_process is not None and self.web_process.poll() is None:
            self.web_process.terminate()
            try:
                self.web_process.wait(timeout=5.0)
            except Exception:
                self.web_process.kill()


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait_listening(process, port: int, what: str, timeout: float = 10.0) -> None:
    """Return once ``process`` accepts connections on 127.0.0.1:``port``: the sink must not
    connect before the viewer listens."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ValueError(f"{what} exited with code {process.returncode}")
        if _listening(port):
            return
        time.sleep(0.05)
    raise ValueError(f"{what} did not listen on 127.0.0.1:{port} within {timeout:g} s")


def new_recording(recording_id: str | None = None, config: ViewConfig | None = None):
    """A recording stream; batched for a file when ``config`` only writes one (file_only)."""
    batcher = file_batcher() if config is not None and config.file_only else None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, batcher_config=batcher)
    # Sensor time is the time of everything shown; the wall clock of logging would only add a
    # second, misleading timeline (and is meaningless when converting a recording).
    rec.set_log_time_enabled(False)
    return rec

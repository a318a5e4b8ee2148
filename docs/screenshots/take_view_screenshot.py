"""Screenshot of a gearmon .rrd as a person sees it in the Rerun viewer, taken headless.

    .venv/bin/python docs/screenshots/take_view_screenshot.py RUN.rrd docs/screenshots/view.png

Starts the `rerun` binary shipped in the rerun-sdk wheel with --headless (an offscreen viewer,
bound to 127.0.0.1 on a free port), opens the file, waits until it has loaded and the viewer's
start-up notices have faded, saves a screenshot and stops the viewer. Needs a Vulkan driver:
on Debian `apt-get install mesa-vulkan-drivers` (Mesa's software rasterizer is enough). See
docs/view.md for the whole command that makes RUN.rrd from a simulated run.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

from services.viewer.sinks import rerun_executable


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rrd", type=Path, help="the .rrd file to show")
    parser.add_argument("png", type=Path, help="where to write the screenshot")
    parser.add_argument("--size", default="1600x1000", help="viewer size in logical points (default %(default)s)")
    parser.add_argument("--settle", type=float, default=8.0, help="seconds to wait after loading (default %(default)s)")
    args = parser.parse_args()
    if not args.rrd.is_file():
        parser.error(f"rrd {args.rrd}: no such file")

    from rerun.experimental import ViewerClient

    port = free_port()
    viewer = subprocess.Popen(
        [rerun_executable(), "--headless", "--bind", "127.0.0.1", "--port", str(port),
         "--window-size", args.size, "--hide-welcome-screen"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            if viewer.poll() is not None:
                sys.exit(f"the headless viewer exited with code {viewer.returncode} (is a Vulkan driver installed?)")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if time.monotonic() > deadline:
                sys.exit("the headless viewer did not start within 30 s")
            time.sleep(0.1)
        client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        client.open(str(args.rrd.resolve()))
        deadline = time.monotonic() + 60
        while client.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(args.settle)
        args.png.parent.mkdir(parents=True, exist_ok=True)
        client.save_screenshot(str(args.png.resolve()))
        print(f"wrote {args.png}")
    finally:
        viewer.terminate()
        try:
            viewer.wait(timeout=10)
        except subprocess.TimeoutExpired:
            viewer.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

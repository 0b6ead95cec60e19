"""A PulseAudio daemon of one test: its own folder, socket and process group, started with
the modules the test names, killed with its group at the end."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path


class PulseDaemon:
    def __init__(self, folder: Path, modules: str) -> None:
        """`modules`: default.pa lines after the native protocol on this daemon's socket."""
        folder.mkdir(exist_ok=True)
        self.folder = folder
        self.socket = folder / "native"
        self.config = folder / "default.pa"
        self.config.write_text(
            f"load-module module-native-protocol-unix socket={self.socket} auth-anonymous=1\n"
            + modules)
        # A client reaches this daemon only: PULSE_SERVER for the tools, HOME and
        # XDG_RUNTIME_DIR so that the daemon keeps its state in the folder.
        self.env = {**os.environ, "HOME": str(folder), "XDG_RUNTIME_DIR": str(folder),
                    "PULSE_SERVER": f"unix:{self.socket}"}
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.process = subprocess.Popen(
            ["pulseaudio", "-n", "-F", str(self.config), "--daemonize=no", "--exit-idle-time=-1",
             "--use-pid-file=no", "--disable-shm=yes", "--log-target=stderr", "-v"],
            env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
        )
        assert self.process.stderr is not None
        for line in self.process.stderr:  # wait for the daemon to say it is ready
            if b"Daemon startup complete" in line:
                return
        raise RuntimeError("pulseaudio exited before it was ready")

    def stop(self) -> None:
        p, self.process = self.process, None
        if p is None:
            return
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
        if p.stderr is not None:
            p.stderr.close()

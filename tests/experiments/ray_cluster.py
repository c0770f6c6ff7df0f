"""A two-node Ray cluster on this machine, loopback only, for the tests that need one.

The cluster: ``ray start --head --node-ip-address=127.0.0.1 --num-cpus=1`` plus a second node
``ray start --address=127.0.0.1:PORT --num-cpus=1``, each in its own session (its daemons and its
worker processes), with a unique temporary directory, free ports and a fresh authentication token,
so that parallel test processes do not collide; stopped at the end by signalling the processes of the
two sessions (``ray stop`` would stop every Ray cluster on the machine, also another test process's).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

# Ray rewrites a loopback --node-ip-address of a joining node to the machine's outward address
# (ray._private.services.resolve_ip_for_localhost); the second node keeps 127.0.0.1 with this
# launcher, so that every server of the test cluster listens on the loopback interface only.
_JOIN = (
    "import sys, ray._private.services as s; s.resolve_ip_for_localhost = lambda h: h; "
    "from ray.scripts.scripts import main; sys.argv = ['ray', *sys.argv[1:]]; main()"
)


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out for port 0 (Linux: 32768 by default)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ray_bin() -> str:
    return str(Path(sys.executable).with_name("ray"))


class Cluster:
    """A head node and one worker node, one CPU each."""

    def __init__(self) -> None:
        self.dir = tempfile.mkdtemp(prefix="lr", dir="/tmp")  # short: unix socket paths ≤ 107
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "RAY_AUTH_TOKEN": os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32)),
            "RAY_USAGE_STATS_ENABLED": "0",
        }
        self.groups: list[int] = []
        # the worker port ranges lie below the kernel's ephemeral ports, from which _free_port draws
        # the other ports: a free port picked for one component cannot fall into a worker range
        base = 10000 + (os.getpid() % ((_ephemeral_low() - 10000) // 100)) * 100
        self._ports = iter(range(base, base + 100, 25))
        self._start(
            [
                ray_bin(),
                "start",
                "--head",
                "--node-ip-address=127.0.0.1",
                f"--port={self.port}",
                f"--temp-dir={self.dir}",
                "--include-dashboard=false",
                "--disable-usage-stats",
            ],
            {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"},  # keeps the head on 127.0.0.1
        )
        self.worker = self.start_worker()

    def _start(self, command: list[str], extra: dict[str, str] | None = None) -> int:
        low = next(self._ports)
        command += [
            "--num-cpus=1",
            f"--dashboard-agent-listen-port={_free_port()}",
            f"--min-worker-port={low}",
            f"--max-worker-port={low + 24}",
        ]
        proc = subprocess.Popen(
            command,
            env={**self.env, **(extra or {})},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # its daemons stay in this process group: one node
        )
        self.groups.append(proc.pid)  # the session id of a session leader is its pid
        output, _ = proc.communicate(timeout=120)
        if proc.returncode != 0:
            self.stop()
            pytest.fail(f"ray start failed: {output[-3000:]}")
        return proc.pid

    def start_worker(self) -> int:
        """Start (another) worker node; its session id."""
        return self._start(
            [
                sys.executable,
                "-c",
                _JOIN,
                "start",
                f"--address={self.address}",
                "--node-ip-address=127.0.0.1",
            ]
        )

    def kill_worker(self) -> None:
        """Kill the worker node (its raylet and its trial processes) at once, like a lost machine."""
        _kill_session(self.worker, signal.SIGKILL)

    def alive_nodes(self) -> int:
        import ray

        return sum(1 for node in ray.nodes() if node["Alive"])

    def replace_worker(self) -> None:
        """Start a new worker node after :meth:`kill_worker` and wait until the cluster has marked
        the killed one dead (its missed health checks take Ray some seconds), so that a later test
        sees two nodes and two CPUs, not three."""
        import ray

        from ladips.experiments.ray_executor import RayExecutor

        self.worker = self.start_worker()
        with RayExecutor(address=self.address):  # connects on loopback, disconnects after
            deadline = time.monotonic() + 120
            while (self.alive_nodes(), ray.cluster_resources().get("CPU", 0)) != (2, 2):
                if time.monotonic() > deadline:
                    pytest.fail(f"the cluster did not settle on two nodes: {ray.nodes()}")
                time.sleep(0.5)

    def stop(self) -> None:
        for session in self.groups:
            _kill_session(session, signal.SIGTERM)
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline and any(_members(g) for g in self.groups):
            time.sleep(0.2)
        for session in self.groups:
            _kill_session(session, signal.SIGKILL)
        shutil.rmtree(self.dir, ignore_errors=True)


def _members(session: int) -> list[int]:
    """The processes of ``session`` (a node's daemons and its workers, which have their own process
    groups but stay in the session)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                if os.getsid(int(entry.name)) == session:
                    pids.append(int(entry.name))
    return pids


def _kill_session(session: int, sig: int) -> None:
    for pid in _members(session):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, sig)

"""A two-node Ray cluster on this machine for the tests: `ray start --head` plus a second `ray start --address`,
one CPU each, in a temporary folder; torn down (both nodes' process groups, by id) even when a test fails."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RAY = Path(sys.executable).with_name("ray")
# a throwaway cluster of this machine: no token authentication (a token file left in ~/.ray by an earlier Ray
# would otherwise switch it on for the head and not for the second node, which then cannot join)
RAY_ENV = {"RAY_AUTH_MODE": "disabled"}


def _start(args: list[str], env: dict[str, str], log: Path) -> tuple[int, str]:
    """Run `ray start ARGS` as the leader of a new process group; (its group id, its output). The node's processes
    stay in that group after `ray start` returns, so killing the group stops exactly this node."""
    with open(log, "w") as out:
        proc = subprocess.Popen([str(RAY), "start", "--num-cpus=1", "--disable-usage-stats", *args], env=env,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        rc = proc.wait(timeout=120)
    text = log.read_text()
    if rc != 0:
        _stop(proc.pid)
        raise RuntimeError(f"ray start {' '.join(args)} failed ({rc}):\n{text[-2000:]}")
    return proc.pid, text


def _stop(group: int, grace_s: float = 2.0) -> None:
    """SIGTERM to the process group, then SIGKILL to whatever is left after grace_s (0: SIGKILL now)."""
    try:
        os.killpg(group, signal.SIGTERM if grace_s > 0 else signal.SIGKILL)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    try:
        os.killpg(group, signal.SIGKILL)
    except ProcessLookupError:
        pass


@dataclass
class LocalCluster:
    address: str  # host:port of the head
    groups: list[int]  # process groups: the head's, the second node's

    def kill_second_node(self) -> None:
        """SIGKILL every process of the second node (its raylet, object store and workers) at once."""
        _stop(self.groups[1], grace_s=0.0)


@contextmanager
def local_cluster(tmp: Path) -> Iterator[LocalCluster]:
    """A head node and a second node, both on this machine, one CPU each."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "RAY_USAGE_STATS_ENABLED": "0", **RAY_ENV}
    groups: list[int] = []
    try:
        head, text = _start(["--head", "--port=0", f"--temp-dir={tmp}", "--include-dashboard=false"], env,
                            tmp / "head.log")
        groups.append(head)
        m = re.search(r"ray start --address='([^']+)'", text)
        if m is None:
            raise RuntimeError(f"no address in `ray start --head`'s output:\n{text[-2000:]}")
        address = m.group(1)
        node, _ = _start([f"--address={address}"], env, tmp / "node.log")
        groups.append(node)
        yield LocalCluster(address, groups)
    finally:
        for s in reversed(groups):
            _stop(s)

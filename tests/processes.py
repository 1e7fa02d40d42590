"""Linux /proc views of processes, for tests that check nothing outlives a run."""

from __future__ import annotations

from pathlib import Path

HAS_PROC = Path("/proc/self/stat").exists()


def _stat_fields(pid: int | str) -> list[str]:
    # the fields after "(comm)", which may itself hold spaces or parentheses
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(_stat_fields(stat.parent.name)[1]) == pid:
                found.append(int(stat.parent.name))
        except OSError:  # the process ended while we looked
            continue
    return found


def is_running(pid: int) -> bool:
    """False once the process has exited (a zombie until whoever adopted it reaps it)."""
    try:
        return _stat_fields(pid)[0] != "Z"
    except OSError:
        return False


def wait_until_ended(pids: list[int], timeout: float, poll: float = 0.05) -> list[int]:
    """Wait up to ``timeout`` seconds for every process of ``pids`` to exit; those still running."""
    import time

    deadline = time.monotonic() + timeout
    while (running := [pid for pid in pids if is_running(pid)]) and time.monotonic() < deadline:
        time.sleep(poll)
    return running

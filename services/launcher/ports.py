"""Is a TCP port free for the router, and if not, who holds it (a stack of ours, or any process this user
may see in /proc), so ``edgetrace up --port`` fails at once with a name instead of a router's traceback."""

from __future__ import annotations

import contextlib
import errno
import os
import socket
from pathlib import Path

LISTEN = "0A"  # TCP_LISTEN in /proc/net/tcp


def busy(port: int, host: str = "127.0.0.1") -> bool:
    """True if ``host:port`` cannot be bound now (something listens on it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return True
            raise
    return False


def listeners(port: int) -> list[tuple[int, str]]:
    """(pid, command line) of the processes listening on TCP ``port`` that this user may inspect."""
    inodes = _listening_inodes(port)
    if not inodes:
        return []
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            targets = {os.readlink(fd) for fd in (entry / "fd").iterdir()}
            if any(f"socket:[{inode}]" in targets for inode in inodes):
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
                found.append((int(entry.name), cmd))
    return sorted(found)


def _listening_inodes(port: int) -> set[str]:
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                local, state, inode = fields[1], fields[3], fields[9]
                if state == LISTEN and int(local.rsplit(":", 1)[1], 16) == port:
                    inodes.add(inode)
    return inodes


def describe_holder(port: int) -> str:
    """Who listens on ``port``, in words, as far as /proc tells this user."""
    held = listeners(port)
    if held:
        return "; ".join(f"pid {pid} ({cmd[:120]})" for pid, cmd in held)
    return ("a process this user cannot see (another user's, or a container's: "
            "'docker compose' publishes 127.0.0.1:7447 too)")

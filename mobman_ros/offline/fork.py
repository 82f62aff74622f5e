"""The helper processes' plumbing: forked (spawn would re-import everything), pipes with large buffers."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys

#: the fork context, None where processes cannot be forked
FORK = mp.get_context("fork") if sys.platform.startswith("linux") else None
_SOCKET_BUFFER = 4 * 1024 * 1024  # bytes: what the reading process may run ahead by, as far as the system allows


def enlarge_buffers(conn) -> None:
    """Give a socket-pair connection large send and receive buffers (best effort: the system caps them)."""
    import socket

    try:
        sock = socket.socket(fileno=os.dup(conn.fileno()))
    except OSError:
        return
    try:
        for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            sock.setsockopt(socket.SOL_SOCKET, option, _SOCKET_BUFFER)
    except OSError:
        pass
    finally:
        sock.close()


def ignore_interrupts() -> None:
    """In a forked helper: Ctrl-C is the parent's to handle (it stops the reader and has the writer close the bag)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

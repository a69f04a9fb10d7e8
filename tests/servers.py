"""Real servers for tests and benchmarks: a listening socket a uvicorn process serves on."""

from __future__ import annotations

import os
import socket
from pathlib import Path


def listening_socket() -> socket.socket:
    """A TCP socket listening on 127.0.0.1 at a port the kernel chose (bound to port 0).

    Hand it to ``uvicorn --fd N`` (``subprocess.Popen(..., pass_fds=(N,))``) and close it here
    once the server has started: the server serves on that port, and no other process can take
    the port in between, as it could one that was found free, let go and bound again later.

    uvicorn wraps an ``--fd`` socket as ``AF_UNIX``, so asyncio leaves Nagle's algorithm on for its
    connections (it sets ``TCP_NODELAY`` on TCP sockets only), and Nagle with delayed ACKs adds
    about 40 ms to an answer. Set on the listening socket, Linux passes ``TCP_NODELAY`` on to
    every connection it accepts: the server's connections are what uvicorn's own would be.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.bind(("127.0.0.1", 0))
        sock.listen(128)
    except BaseException:
        sock.close()
        raise
    return sock


CHECKOUT = Path(__file__).resolve().parents[1]


def checkout_pythonpath() -> str:
    """``PYTHONPATH`` for a child process that runs this checkout's code rather than an installed
    copy: the repository root (``planner``, ``api``, ``tests``) and ``client/`` (the client
    distribution's ``roadheader_client``, which ``api`` imports)."""
    return os.pathsep.join([str(CHECKOUT), str(CHECKOUT / "client")])
